# The paper's ablation (Table 2) as a sweep on the running RayCluster pico-ray: KubeRay's submitter Job runs
# `ray job submit -- <entrypoint>` against the head. Trials log to MLflow (nested runs under one parent), share
# the caches on /shared and write Tune's state to /shared/sweeps (resumable: --resume --name ablation).
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: pico-ablation
spec:
  clusterSelector:
    ray.io/cluster: pico-ray
  entrypoint: >-
    python /app/sweeps/ablation.py --address auto --data /data/SurgRIPE --storage /shared/sweeps
    --out /shared/runs/sweeps --tracking-uri http://pico-mlflow:5000
  submissionMode: K8sJobMode
  submitterPodTemplate:
    metadata:
      labels:
        app.kubernetes.io/name: ray-job-submitter
    spec:
      restartPolicy: Never
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 1000
        runAsGroup: 1000
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: ray-job-submitter
          image: pico-dist
          resources:
            requests:
              cpu: 200m
              memory: 512Mi
            limits:
              cpu: "1"
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            capabilities:
              drop: ["ALL"]
