# DDP on the GPUs of one machine (override the count: --num_processes 8):
# accelerate launch --config_file configs/accelerate/multi_gpu.yaml train.py --config configs/paper.yaml ...
compute_environment: LOCAL_MACHINE
distributed_type: MULTI_GPU
num_machines: 1
machine_rank: 0
num_processes: 4
gpu_ids: all
mixed_precision: bf16
rdzv_backend: static
same_network: true
main_training_function: main
use_cpu: false
