# gpu: NVIDIA nodes (the device plugin advertises nvidia.com/gpu): Ray workers with one GPU each, autoscaled 0..8
# (one trial per GPU: sweeps/ablation.py --gpus-per-trial 1), and the multi-node Job as 2 machines × 8 GPUs.
#   kubectl apply -k k8s/overlays/gpu
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
patches:
  - path: train-multinode.yaml
  - target:
      kind: RayCluster
      name: pico-ray
    patch: |-
      - op: replace
        path: /spec/workerGroupSpecs/0/groupName
        value: gpu
      - op: replace
        path: /spec/workerGroupSpecs/0/maxReplicas
        value: 8
      - op: replace
        path: /spec/workerGroupSpecs/0/template/spec/containers/0/resources
        value:
          requests: {cpu: "8", memory: 48Gi, nvidia.com/gpu: 1}
          limits: {cpu: "8", memory: 48Gi, nvidia.com/gpu: 1}
      - op: add
        path: /spec/workerGroupSpecs/0/template/spec/tolerations
        value:
          - {key: nvidia.com/gpu, operator: Exists, effect: NoSchedule}
