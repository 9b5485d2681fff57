# The stores answer only the MLflow server (and the bucket Job); everything else talks to MLflow.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: pico-postgres
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: postgres
  policyTypes: ["Ingress"]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              app.kubernetes.io/name: mlflow
      ports:
        - port: 5432
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: pico-minio
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: minio
  policyTypes: ["Ingress"]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              app.kubernetes.io/name: mlflow
        - podSelector:
            matchLabels:
              app.kubernetes.io/name: minio-bucket
      ports:
        - port: 9000
