# Joins the shards of campaign-job.yaml into /out/merged (runs.csv, summary.md, shard.json):
# `hil campaign merge` refuses missing, duplicate or foreign shards and names them.
apiVersion: batch/v1
kind: Job
metadata:
  name: hil-campaign-merge
spec:
  backoffLimit: 0
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: hil:latest
          command: ["sh", "-c"]
          args:
            - exec hil campaign merge /out/shard-* --out /out/merged
          resources:
            requests:
              cpu: "1"
              memory: 8Gi
          volumeMounts:
            - name: out
              mountPath: /out
      volumes:
        - name: out
          persistentVolumeClaim:
            claimName: hil-campaign-out
