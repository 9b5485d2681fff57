# DDP over 2 machines x 8 GPUs. Run on every node with its own --machine_rank (0 on the main node):
# accelerate launch --config_file configs/accelerate/multi_node.yaml --machine_rank $RANK \
#   --main_process_ip $MASTER_ADDR train.py --config configs/paper.yaml data.root=/data/SurgRIPE
compute_environment: LOCAL_MACHINE
distributed_type: MULTI_GPU
num_machines: 2
machine_rank: 0
main_process_ip: 10.0.0.1
main_process_port: 29500
num_processes: 16
gpu_ids: all
mixed_precision: bf16
rdzv_backend: static
same_network: true
use_cpu: false
