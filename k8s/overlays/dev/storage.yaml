# One node: ReadWriteOnce is enough (every pod runs there), and small.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: pico-data
spec:
  accessModes: ["ReadWriteOnce"]
  resources:
    requests:
      storage: 1Gi
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: pico-shared
spec:
  accessModes: ["ReadWriteOnce"]
  resources:
    requests:
      storage: 5Gi
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: pico-minio
spec:
  resources:
    requests:
      storage: 2Gi
