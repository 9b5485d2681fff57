# The Ray cluster the sweeps run on: a head (the sweep driver and Tune; no trials: num-cpus 0) and a worker group
# that KubeRay's autoscaler grows from minReplicas to maxReplicas as trials ask for resources. The gpu overlay gives
# each worker GPUs; the dev overlay one small CPU worker. Every pod runs the training image (docker/Dockerfile,
# Ray 2.60 inside) and mounts the data (read-only) and the shared volume (caches, Tune storage, runs).
apiVersion: ray.io/v1
kind: RayCluster
metadata:
  name: pico-ray
spec:
  rayVersion: "2.60.1"
  enableInTreeAutoscaling: true
  autoscalerOptions:
    upscalingMode: Default
    idleTimeoutSeconds: 300
    resources:
      requests:
        cpu: 250m
        memory: 512Mi
      limits:
        cpu: 500m
        memory: 1Gi
    securityContext:
      runAsNonRoot: true
      allowPrivilegeEscalation: false
      capabilities:
        drop: ["ALL"]
      seccompProfile:
        type: RuntimeDefault
  headGroupSpec:
    rayStartParams:
      num-cpus: "0"
      dashboard-host: "0.0.0.0"
    template:
      metadata:
        labels:
          app.kubernetes.io/name: ray-head
      spec:
        securityContext:
          runAsNonRoot: true
          runAsUser: 1000
          runAsGroup: 1000
          fsGroup: 1000
          seccompProfile:
            type: RuntimeDefault
        containers:
          - name: ray-head
            image: pico-dist
            ports:
              - name: gcs
                containerPort: 6379
              - name: dashboard
                containerPort: 8265
              - name: client
                containerPort: 10001
            env: &ray-env
              - name: MLFLOW_TRACKING_URI
                value: http://pico-mlflow:5000
              - name: MLFLOW_TRACKING_USERNAME  # the server lets in only its users (k8s/base/mlflow.yaml)
                valueFrom:
                  secretKeyRef:
                    name: pico-mlflow-client
                    key: username
              - name: MLFLOW_TRACKING_PASSWORD
                valueFrom:
                  secretKeyRef:
                    name: pico-mlflow-client
                    key: password
              - name: PICO_CACHE_DIR  # the frame and pseudo-depth caches: built once, shared by every trial
                value: /shared/cache
            resources:
              requests:
                cpu: "2"
                memory: 8Gi
              limits:
                cpu: "4"
                memory: 8Gi
            securityContext: &container-security
              allowPrivilegeEscalation: false
              capabilities:
                drop: ["ALL"]
            volumeMounts: &ray-mounts
              - name: data
                mountPath: /data
                readOnly: true
              - name: shared
                mountPath: /shared
              - name: dshm
                mountPath: /dev/shm
        volumes: &ray-volumes
          - name: data
            persistentVolumeClaim:
              claimName: pico-data
              readOnly: true
          - name: shared
            persistentVolumeClaim:
              claimName: pico-shared
          - name: dshm  # Ray's object store and DataLoader workers use shared memory
            emptyDir:
              medium: Memory
              sizeLimit: 8Gi
  workerGroupSpecs:
    - groupName: workers
      replicas: 0
      minReplicas: 0
      maxReplicas: 4
      rayStartParams: {}
      template:
        metadata:
          labels:
            app.kubernetes.io/name: ray-worker
        spec:
          securityContext:
            runAsNonRoot: true
            runAsUser: 1000
            runAsGroup: 1000
            fsGroup: 1000
            seccompProfile:
              type: RuntimeDefault
          containers:
            - name: ray-worker
              image: pico-dist
              env: *ray-env
              resources:
                requests:
                  cpu: "4"
                  memory: 16Gi
                limits:
                  cpu: "4"
                  memory: 16Gi
              securityContext: *container-security
              volumeMounts: *ray-mounts
          volumes: *ray-volumes
