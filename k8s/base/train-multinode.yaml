# Multi-node DDP with `accelerate launch` (configs/accelerate/multi_node.yaml: num_machines 2, port 29500): an
# Indexed Job runs one pod per machine, its completion index the machine rank; pod 0 (pico-train-0, reached through
# the headless Service pico-train) is the main process. Created suspended: start it with
#   kubectl -n pico patch job pico-train --type=merge -p '{"spec":{"suspend":false}}'
apiVersion: v1
kind: Service
metadata:
  name: pico-train
  labels:
    app.kubernetes.io/name: pico-train
spec:
  clusterIP: None
  publishNotReadyAddresses: true  # rank 1 resolves rank 0 before any pod is ready
  selector:
    app.kubernetes.io/name: pico-train
  ports:
    - name: rendezvous
      port: 29500
      targetPort: 29500
---
apiVersion: batch/v1
kind: Job
metadata:
  name: pico-train
  labels:
    app.kubernetes.io/name: pico-train
spec:
  suspend: true
  completionMode: Indexed
  completions: 2  # = num_machines
  parallelism: 2  # all machines at once
  backoffLimit: 0  # a lost rank stalls the others: fail the Job and resume from last.pt (train.output.resume=auto)
  template:
    metadata:
      labels:
        app.kubernetes.io/name: pico-train
    spec:
      subdomain: pico-train  # pods are pico-train-<index>.pico-train
      restartPolicy: Never
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 1000
        runAsGroup: 1000
        fsGroup: 1000
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: train
          image: pico-dist
          command: ["bash", "-c"]
          args:
            - >-
              exec accelerate launch --config_file configs/accelerate/multi_node.yaml
              --machine_rank "$JOB_COMPLETION_INDEX" --main_process_ip pico-train-0.pico-train
              --main_process_port 29500 $PICO_ACCELERATE_ARGS
              train.py --config "$PICO_TRAIN_CONFIG" data.root="$PICO_DATA_ROOT"
              train.output.dir=/shared/runs/multinode train.output.resume=auto $PICO_TRAIN_OVERRIDES
          ports:
            - name: rendezvous
              containerPort: 29500
          env:
            - name: PICO_TRAIN_CONFIG
              value: configs/paper.yaml
            - name: PICO_DATA_ROOT
              value: /data/SurgRIPE
            - name: PICO_ACCELERATE_ARGS  # extra `accelerate launch` options (the dev overlay: CPU processes)
              value: ""
            - name: PICO_TRAIN_OVERRIDES  # extra dotted overrides of the config
              value: ""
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
            - name: PICO_CACHE_DIR
              value: /shared/cache
          resources:
            requests:
              cpu: "8"
              memory: 32Gi
            limits:
              cpu: "8"
              memory: 32Gi
          securityContext:
            allowPrivilegeEscalation: false
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /data
              readOnly: true
            - name: shared
              mountPath: /shared
            - name: dshm
              mountPath: /dev/shm
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: pico-data
            readOnly: true
        - name: shared
          persistentVolumeClaim:
            claimName: pico-shared
        - name: dshm
          emptyDir:
            medium: Memory
            sizeLimit: 16Gi
