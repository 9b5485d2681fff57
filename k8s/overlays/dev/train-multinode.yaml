# 2 "machines" × 1 CPU process each (gloo), the smoke config on the smoke sweep's synthetic data.
apiVersion: batch/v1
kind: Job
metadata:
  name: pico-train
spec:
  template:
    spec:
      containers:
        - name: train
          env:
            - name: PICO_TRAIN_CONFIG
              value: configs/smoke.yaml
            - name: PICO_DATA_ROOT
              value: /shared/data/smoke
            - name: PICO_ACCELERATE_ARGS
              value: --num_processes 2 --mixed_precision no
          resources:
            requests:
              cpu: "1"
              memory: 2Gi
            limits:
              cpu: "1"
              memory: 2Gi
      volumes:
        - name: dshm
          emptyDir:
            medium: Memory
            sizeLimit: 1Gi
