# 2 machines × 8 GPUs (configs/accelerate/multi_node.yaml: num_processes 16, bf16).
apiVersion: batch/v1
kind: Job
metadata:
  name: pico-train
spec:
  template:
    spec:
      tolerations:
        - key: nvidia.com/gpu
          operator: Exists
          effect: NoSchedule
      containers:
        - name: train
          resources:
            requests:
              cpu: "32"
              memory: 256Gi
              nvidia.com/gpu: 8
            limits:
              cpu: "32"
              memory: 256Gi
              nvidia.com/gpu: 8
