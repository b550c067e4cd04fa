# A campaign as a Kubernetes Indexed Job: pod I runs shard I/N of the grid (`hil campaign
# --shard`, 0-based like JOB_COMPLETION_INDEX), N = completions. Every shard writes its own
# directory on a shared volume (campaign-pvc.yaml); merge-job.yaml joins them
# (docs/campaign.md):
#
#   kubectl apply -f deploy/k8s/campaign-pvc.yaml
#   kubectl apply -f deploy/k8s/campaign-job.yaml
#   kubectl wait --for=condition=complete --timeout=1h job/hil-campaign
#   kubectl apply -f deploy/k8s/merge-job.yaml
#
# Keep SHARDS equal to completions.
apiVersion: batch/v1
kind: Job
metadata:
  name: hil-campaign
spec:
  completionMode: Indexed
  completions: 16
  parallelism: 16
  # A failed shard is retried on its own (Kubernetes >= 1.29); the others are not rerun.
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: shard
          image: hil:latest
          env:
            - name: SHARDS
              value: "16"
            - name: SPEC
              value: /opt/hil/config/campaigns/paper-grid.toml
          command: ["sh", "-c"]
          args:
            - >-
              exec hil campaign "$SPEC"
              --shard "$JOB_COMPLETION_INDEX/$SHARDS"
              --threads 4
              --out "/out/shard-$JOB_COMPLETION_INDEX"
          resources:
            requests:
              cpu: "4"
              memory: 1Gi
            limits:
              cpu: "4"
              memory: 1Gi
          volumeMounts:
            - name: out
              mountPath: /out
      volumes:
        - name: out
          persistentVolumeClaim:
            claimName: hil-campaign-out
