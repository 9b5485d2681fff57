# Ray cluster launcher config for the sweeps (AWS; other providers change `provider` and `node_config` only).
# Written by sweeps/cluster_files.py (edit it, then `python sweeps/cluster_files.py`): do not edit here.
#
#   ray get-auth-token --generate                    # once, where you run `ray up`: the cluster's token
#   ray up -y sweeps/cluster.yaml                    # head node; GPU workers are added as trials need them
#   ray submit sweeps/cluster.yaml sweeps/ablation.py -- --address auto --data /data/SurgRIPE \
#       --storage s3://my-bucket/pico-sweeps --tracking-uri http://mlflow.internal:5000
#   ray down -y sweeps/cluster.yaml
#
# Every node runs the training image built from docker/Dockerfile (the project and its pinned dependencies):
# push it to a registry the nodes can pull from and set `docker.image` below. Multi-node trials need shared
# storage for Tune's checkpoints (--storage s3://... or an NFS path) and a reachable MLflow server. The same
# token, start commands and checks as sweeps/cluster-onprem.yaml (the lab machines' file).
cluster_name: pico-sweeps
max_workers: 8
upscaling_speed: 1.0
idle_timeout_minutes: 10

docker:
  image: ghcr.io/pico-dist/pico-dist:0.1.0-cuda12.8  # built from docker/Dockerfile; pinned tag
  container_name: pico
  pull_before_run: true
  run_options:
    - --ulimit nofile=65536:65536
    - --shm-size=16g  # DataLoader workers share batches through /dev/shm

provider:
  type: aws
  region: us-west-2
  availability_zone: us-west-2a,us-west-2b
  cache_stopped_nodes: true

auth:
  ssh_user: ubuntu

available_node_types:
  head:
    # The sweep driver, the Tune controller and (optionally) the MLflow server: no GPU.
    resources: {"CPU": 4}
    node_config:
      InstanceType: m5.xlarge
      BlockDeviceMappings:
        - DeviceName: /dev/sda1
          Ebs: {VolumeSize: 200}
    min_workers: 0
    max_workers: 0
  gpu_worker:
    # One trial per GPU by default (--gpus-per-trial 1): 4 trials on each g5.12xlarge.
    resources: {"CPU": 48, "GPU": 4}
    node_config:
      InstanceType: g5.12xlarge
      BlockDeviceMappings:
        - DeviceName: /dev/sda1
          Ebs: {VolumeSize: 300}
    min_workers: 0
    max_workers: 8

head_node_type: head

# The cluster's Ray token (generated where `ray up` runs) on every node.
file_mounts:
  ~/.ray/auth_token: ~/.ray/auth_token
cluster_synced_files: []
file_mounts_sync_continuously: false
rsync_exclude: ["**/.git", "**/.venv", "**/__pycache__", "data/", "runs/"]
rsync_filter: [".gitignore"]

initialization_commands: []
# The image already holds the project; these turn token auth on and check the project on every node.
setup_commands:
  - grep -qxF 'export RAY_AUTH_MODE=token' ~/.bashrc || echo 'export RAY_AUTH_MODE=token' >> ~/.bashrc
  - python -c "import pico_dist, ray, torch; assert pico_dist.__file__, 'a folder pico_dist shadows the package'; print('pico_dist', pico_dist.__file__, 'ray', ray.__version__, 'torch', torch.__version__, 'cuda', torch.cuda.is_available())"
head_setup_commands: []
worker_setup_commands: []

head_start_ray_commands:
  - ray stop
  - ulimit -n 65536; ray start --head --port=6379 --object-manager-port=8076 --autoscaling-config=~/ray_bootstrap_config.yaml
worker_start_ray_commands:
  - ray stop
  - ulimit -n 65536; ray start --address=$RAY_HEAD_IP:6379 --object-manager-port=8076
