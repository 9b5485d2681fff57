# DeepSpeed ZeRO-2 (optimizer states and gradients sharded across GPUs); GPUs only:
# accelerate launch --config_file configs/accelerate/deepspeed_zero2.yaml --num_processes 4 train.py --config configs/paper.yaml ...
compute_environment: LOCAL_MACHINE
distributed_type: DEEPSPEED
deepspeed_config:
  deepspeed_config_file: configs/deepspeed/zero2.json
  zero3_init_flag: false
num_machines: 1
machine_rank: 0
num_processes: 2
rdzv_backend: static
same_network: true
use_cpu: false
