# The pico_dist stack on Kubernetes: KubeRay cluster + the ablation sweep, MLflow on PostgreSQL with MinIO
# artifacts, and the multi-node `accelerate launch` training Job. Render an overlay, not the base:
#   kubectl kustomize k8s/overlays/dev | kubectl apply -f -      (or: kubectl apply -k k8s/overlays/dev)
# Needs: the KubeRay operator (CRDs ray.io/v1), Secrets pico-postgres, pico-minio, pico-mlflow-auth (the MLflow
# server's admin and CSRF key) and pico-mlflow-client (the user the Ray and training pods log in as) (never in
# the repo; docs/deployment.md: "From an empty cluster to a running sweep and the MLflow UI" creates them, "A server
# that lets in only its users" says what each holds).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: pico
labels:
  - pairs:
      app.kubernetes.io/part-of: pico-dist
resources:
  - namespace.yaml
  - storage.yaml
  - postgres.yaml
  - minio.yaml
  - mlflow.yaml
  - raycluster.yaml
  - rayjob-ablation.yaml
  - train-multinode.yaml
  - networkpolicy.yaml
images:
  - name: pico-dist  # the training image, docker/Dockerfile
    newName: ghcr.io/pico-dist/pico-dist
    newTag: 0.1.0-cuda12.8
  - name: pico-mlflow  # docker/mlflow.Dockerfile
    newName: ghcr.io/pico-dist/pico-mlflow
    newTag: 3.18.0
