# The volume every shard of campaign-job.yaml writes to and merge-job.yaml reads: it must be
# mountable by many pods at once (ReadWriteMany: NFS, CephFS, a cloud file store).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: hil-campaign-out
spec:
  accessModes: ["ReadWriteMany"]
  resources:
    requests:
      storage: 10Gi
