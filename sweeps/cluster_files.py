"""Write the two Ray cluster launcher files from one source: ``sweeps/cluster.yaml`` (AWS, the image from docker/) and
``sweeps/cluster-onprem.yaml`` (Ray's local provider: a few lab machines over SSH).

    python sweeps/cluster_files.py            # rewrite both after editing this file
    python sweeps/cluster_files.py --check    # exit 1 when a committed file differs from what this writes (a test)

What they share is defined once here and pasted into both: the Ray token on every node (`TOKEN_MOUNT`,
`AUTH_SETUP`), the check that each node imports the project (`CHECK_SETUP`), the start commands (`HEAD_START`,
`WORKER_START`) and the rsync options. YAML anchors do not cross files, hence a generator.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import yaml

HERE = Path(__file__).resolve().parent

#: The cluster's Ray token, generated once where `ray up` runs (`ray get-auth-token --generate`), on every node.
TOKEN_MOUNT = {"~/.ray/auth_token": "~/.ray/auth_token"}

#: Token authentication on for every login shell of a node: the ones `ray start`, `ray submit`'s `python` and so the
#: driver, the autoscaler and the trials run in (the launcher runs each command in `bash --login -i` after sourcing
#: ~/.bashrc). Every node and client of one cluster must be in the same mode.
AUTH_SETUP = ["grep -qxF 'export RAY_AUTH_MODE=token' ~/.bashrc || echo 'export RAY_AUTH_MODE=token' >> ~/.bashrc"]

#: The on-prem nodes' environment: the project's venv, first on PATH of every login shell, with torch pinned first
#: (as `make setup` does) and the project installed editable from the synced ~/pico-dist (so its configs/ are the
#: sweeps' default configs). Re-run by every `ray up`: pip skips what is installed.
VENV_PATH = [
    "grep -qxF 'export PATH=\"$HOME/pico-venv/bin:$PATH\"' ~/.bashrc"
    " || echo 'export PATH=\"$HOME/pico-venv/bin:$PATH\"' >> ~/.bashrc",
]
VENV_INSTALL = [
    "test -x ~/pico-venv/bin/python || python3 -m venv ~/pico-venv",
    "pip install --quiet torch==2.14.1 torchvision==0.29.1",
    'pip install --quiet -e "$HOME/pico-dist[synth]"',
]

#: Every node imports the project, Ray and torch from the environment the trials use (and says whether CUDA works);
#: a folder named pico_dist in the home (the login shell's working folder) would shadow the package: it fails then.
CHECK_SETUP = [
    "python -c \"import pico_dist, ray, torch; assert pico_dist.__file__, 'a folder pico_dist shadows the package';"
    " print('pico_dist', pico_dist.__file__, 'ray', ray.__version__, 'torch', torch.__version__,"
    " 'cuda', torch.cuda.is_available())\""
]

#: `ray start` detects each node's CPUs and GPUs itself (no --num-gpus): a trial asks for --gpus-per-trial of them.
#: The dashboard listens on the head's 127.0.0.1 (`ray dashboard CLUSTER.yaml` forwards it over SSH). A user whose
#: hard limit of open files is lower keeps it (`ulimit` says so; Ray starts all the same).
HEAD_START = [
    "ray stop",
    "ulimit -n 65536; ray start --head --port=6379 --object-manager-port=8076"
    " --autoscaling-config=~/ray_bootstrap_config.yaml",
]
WORKER_START = [
    "ray stop",
    "ulimit -n 65536; ray start --address=$RAY_HEAD_IP:6379 --object-manager-port=8076",
]

RSYNC_EXCLUDE = ["**/.git", "**/.venv", "**/__pycache__", "data/", "runs/"]
RSYNC_FILTER = [".gitignore"]

#: The project synced to ~/pico-dist on every on-prem node (paths relative to the repository root, where `ray up`
#: runs): what `pip install -e` and the sweeps need, not the venv, data or runs. Not ~/pico_dist: `ray submit` runs
#: ~/ablation.py, so ~ is first on its sys.path, and a folder named like the package there would shadow it.
PROJECT_MOUNTS = {
    f"~/pico-dist/{path}": f"./{path}"
    for path in ("pico_dist", "configs", "sweeps", "pyproject.toml", "README.md", "train.py")
}


def _scalar(value: object) -> str:
    text = yaml.safe_dump(value, default_flow_style=True, width=10_000, allow_unicode=True).strip()
    return text.removesuffix("\n...").removesuffix("...").strip()


def _list(items: list[str], indent: int = 2) -> str:
    return "\n".join(f"{' ' * indent}- {_scalar(item)}" for item in items)


def _mapping(items: dict[str, str], indent: int = 2) -> str:
    return "\n".join(f"{' ' * indent}{_scalar(k)}: {_scalar(v)}" for k, v in items.items())


#: The tail both files share: how the file mounts sync, and what starts Ray on the head and the workers.
SYNC = """\
cluster_synced_files: []
file_mounts_sync_continuously: false
{rsync}

initialization_commands: []"""
START = """\
head_setup_commands: []
worker_setup_commands: []

head_start_ray_commands:
{head_start}
worker_start_ray_commands:
{worker_start}"""


def _common() -> dict[str, str]:
    parts = _parts()
    return {**parts, "sync": SYNC.format(**parts), "start": START.format(**parts)}


def _parts() -> dict[str, str]:
    return {
        "token_mount": _mapping(TOKEN_MOUNT),
        "auth_setup": _list(AUTH_SETUP),
        "check_setup": _list(CHECK_SETUP),
        "venv_setup": _list(VENV_PATH + VENV_INSTALL),
        "project_mounts": _mapping(PROJECT_MOUNTS),
        "head_start": _list(HEAD_START),
        "worker_start": _list(WORKER_START),
        "rsync": f"rsync_exclude: {json.dumps(RSYNC_EXCLUDE)}\nrsync_filter: {json.dumps(RSYNC_FILTER)}",
    }


GENERATED = "# Written by sweeps/cluster_files.py (edit it, then `python sweeps/cluster_files.py`): do not edit here."

AWS = """\
# Ray cluster launcher config for the sweeps (AWS; other providers change `provider` and `node_config` only).
{generated}
#
#   ray get-auth-token --generate                    # once, where you run `ray up`: the cluster's token
#   ray up -y sweeps/cluster.yaml                    # head node; GPU workers are added as trials need them
#   ray submit sweeps/cluster.yaml sweeps/ablation.py -- --address auto --data /data/SurgRIPE \\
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
    resources: {{"CPU": 4}}
    node_config:
      InstanceType: m5.xlarge
      BlockDeviceMappings:
        - DeviceName: /dev/sda1
          Ebs: {{VolumeSize: 200}}
    min_workers: 0
    max_workers: 0
  gpu_worker:
    # One trial per GPU by default (--gpus-per-trial 1): 4 trials on each g5.12xlarge.
    resources: {{"CPU": 48, "GPU": 4}}
    node_config:
      InstanceType: g5.12xlarge
      BlockDeviceMappings:
        - DeviceName: /dev/sda1
          Ebs: {{VolumeSize: 300}}
    min_workers: 0
    max_workers: 8

head_node_type: head

# The cluster's Ray token (generated where `ray up` runs) on every node.
file_mounts:
{token_mount}
{sync}
# The image already holds the project; these turn token auth on and check the project on every node.
setup_commands:
{auth_setup}
{check_setup}
{start}
"""

ONPREM = """\
# Ray's on-premise cluster launcher (provider type local) for the sweeps on a few lab machines, over SSH.
{generated}
#
#   ray get-auth-token --generate                    # once, where you run `ray up`: the cluster's token (without
#                                                    # it `ray up` stops at the file mounts, naming ~/.ray/auth_token)
#   ray up -y sweeps/cluster-onprem.yaml             # from the repository root (the file mounts are relative to it)
#   ray submit sweeps/cluster-onprem.yaml sweeps/ablation.py -- --address auto --data /data/SurgRIPE \\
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
{project_mounts}
{token_mount}
{sync}
# Token auth and the venv on PATH for every login shell, the venv (created once; pip skips what is installed), the
# check that the project imports.
setup_commands:
{auth_setup}
{venv_setup}
{check_setup}
{start}
"""

FILES = {"cluster.yaml": AWS, "cluster-onprem.yaml": ONPREM}


def render() -> dict[str, str]:
    """File name (in sweeps/) -> its text."""
    common = {**_common(), "generated": GENERATED}
    return {name: template.format(**common) for name, template in FILES.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=__doc__)
    parser.add_argument("--check", action="store_true", help="only compare: exit 1 when a file differs")
    args = parser.parse_args(argv)
    stale = []
    for name, text in render().items():
        path = HERE / name
        if path.is_file() and path.read_text() == text:
            continue
        if args.check:
            stale.append(name)
        else:
            path.write_text(text)
            print(f"wrote {path}")
    if stale:
        print(f"error: sweeps/{', sweeps/'.join(stale)}: differ from sweeps/cluster_files.py's output; run it")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
