# accelerate launch --config_file configs/accelerate/single_gpu.yaml train.py --config configs/paper.yaml ...
compute_environment: LOCAL_MACHINE
distributed_type: 'NO'
num_machines: 1
num_processes: 1
gpu_ids: '0'
mixed_precision: bf16
dynamo_config: {}
use_cpu: false
