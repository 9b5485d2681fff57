# Ray's on-premise cluster launcher (provider type local) for the sweeps on a few lab machines, over SSH.
# Written by sweeps/cluster_files.py (edit it, then `python sweeps/cluster_files.py`): do not edit here.
#
#   ray get-auth-token --generate                    # once, where you run `ray up`: the cluster's token (without
#                                                    # it `ray up` stops at the file mounts, naming ~/.ray/auth_token)
#   ray up -y sweeps/cluster-onprem.yaml             # from the repository root (the file mounts are relative to it)
#   ray submit sweeps/cluster-onprem.yaml sweeps/ablation.py -- --address auto --data /data/SurgRIPE \
#       --tracking-uri http://mlflow.lab:5000
#   ray down -y sweeps/cluster-onprem.yaml           # `ray stop` on the head; then run `ray stop` on each worker
#                                                    # machine (the local provider only marks them free)
#
# Each machine needs: an SSH server on port 22 (the local provider has no SSH port setting) letting `ssh_user` in
# with `ssh_private_key`, rsync, Python 3.11 or newer with its venv module (the same minor version on every
# machine), and for its GPUs the NVIDIA driver (torch's wheels bring CUDA). The setup commands below make a venv
# ~/pico-venv with the project installed from ~/pico-dist, first on PATH of every login shell: the `python` that
# `ray submit` runs, `ray start` and so every trial use it (keep no folder named pico_dist in the home: it would
# shadow the package). --data, --out and --config are paths on the head (the sweep's driver runs there); with
# worker machines, put --out and --storage on a folder every machine mounts at the same path (NFS). A worker
# machine: add its address to `worker_ips` and run `ray up` again.
cluster_name: pico-onprem

provider:
  type: local
  head_ip: HEAD_IP    # fill in: the head machine's address or host name (it runs the driver, Tune and trials)
  worker_ips: []      # the other machines, e.g. [10.0.0.12, 10.0.0.13]; each joins with all of its GPUs

auth:
  ssh_user: SSH_USER                    # fill in: the account on every machine (the same name everywhere)
  ssh_private_key: ~/.ssh/id_ed25519    # its key where you run `ray up` (the launcher copies it to the head)

# min_workers and max_workers default to the number of worker_ips: every listed machine joins.
upscaling_speed: 1.0
idle_timeout_minutes: 5

# The project (what `pip install -e` and the sweeps need; not the venv, data or runs) and the cluster's Ray token.
file_mounts:
  ~/pico-dist/pico_dist: ./pico_dist
  ~/pico-dist/configs: ./configs
  ~/pico-dist/sweeps: ./sweeps
  ~/pico-dist/pyproject.toml: ./pyproject.toml
  ~/pico-dist/README.md: ./README.md
  ~/pico-dist/train.py: ./train.py
  ~/.ray/auth_token: ~/.ray/auth_token
cluster_synced_files: []
file_mounts_sync_continuously: false
rsync_exclude: ["**/.git", "**/.venv", "**/__pycache__", "data/", "runs/"]
rsync_filter: [".gitignore"]

initialization_commands: []
# Token auth and the venv on PATH for every login shell, the venv (created once; pip skips what is installed), the
# check that the project imports.
setup_commands:
  - grep -qxF 'export RAY_AUTH_MODE=token' ~/.bashrc || echo 'export RAY_AUTH_MODE=token' >> ~/.bashrc
  - grep -qxF 'export PATH="$HOME/pico-venv/bin:$PATH"' ~/.bashrc || echo 'export PATH="$HOME/pico-venv/bin:$PATH"' >> ~/.bashrc
  - test -x ~/pico-venv/bin/python || python3 -m venv ~/pico-venv
  - pip install --quiet torch==2.14.1 torchvision==0.29.1
  - pip install --quiet -e "$HOME/pico-dist[synth]"
  - python -c "import pico_dist, ray, torch; assert pico_dist.__file__, 'a folder pico_dist shadows the package'; print('pico_dist', pico_dist.__file__, 'ray', ray.__version__, 'torch', torch.__version__, 'cuda', torch.cuda.is_available())"
head_setup_commands: []
worker_setup_commands: []

head_start_ray_commands:
  - ray stop
  - ulimit -n 65536; ray start --head --port=6379 --object-manager-port=8076 --autoscaling-config=~/ray_bootstrap_config.yaml
worker_start_ray_commands:
  - ray stop
  - ulimit -n 65536; ray start --address=$RAY_HEAD_IP:6379 --object-manager-port=8076
