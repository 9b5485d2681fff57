# pico-data: the SurgRIPE-layout data (read-only in the pods). pico-shared: what all pods share — the pseudo-depth
# and frame caches (PICO_CACHE_DIR, built once, read by every trial), Tune's storage, training runs. Both
# ReadWriteMany (NFS, EFS, Filestore, CephFS ...) so that every node mounts them; the dev overlay (one node)
# makes them ReadWriteOnce.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: pico-data
spec:
  accessModes: ["ReadWriteMany"]
  resources:
    requests:
      storage: 100Gi
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: pico-shared
spec:
  accessModes: ["ReadWriteMany"]
  resources:
    requests:
      storage: 200Gi
