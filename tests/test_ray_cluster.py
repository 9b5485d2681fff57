"""The Ray cluster launcher files and `ray up` / `ray submit` for real: both cluster files through Ray's own config
validation, the sweep scripts run as `ray submit` runs them (a copy, from another folder), and the on-prem file
brought up over SSH on localhost with the smoke `ray submit` line of docs/sweeps.md (slow)."""

from __future__ import annotations

import copy
import importlib.util
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
import yaml
from helpers import BIN, RAY_GROUP, ROOT, error_line, run_failing

# sshd on 127.0.0.1:22 and `ray start --head` on Ray's default ports: one worker runs these, in turn (RAY_GROUP).
pytestmark = pytest.mark.xdist_group(RAY_GROUP)

SWEEPS = ROOT / "sweeps"
SWEEP_ENV = {"RAY_DEDUP_LOGS": "0", "TQDM_DISABLE": "1", "PYTHONUNBUFFERED": "1", "RAY_USAGE_STATS_ENABLED": "0"}


def cluster_files():
    """sweeps/cluster_files.py as a module (the generator of both cluster files)."""
    spec = importlib.util.spec_from_file_location("cluster_files", SWEEPS / "cluster_files.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def load(name: str) -> dict:
    return yaml.safe_load((SWEEPS / name).read_text())


def docs_submit_command() -> list[str]:
    """The smoke `ray submit` line of docs/sweeps.md ("Three ways to run a sweep"; the one the slow test runs),
    split as the shell would."""
    page = (ROOT / "docs" / "sweeps.md").read_text()
    prefix = "ray submit sweeps/cluster-onprem.yaml sweeps/ablation.py -- --smoke"
    lines = [line for line in page.splitlines() if line.startswith(prefix)]
    assert len(lines) == 1, f"docs/sweeps.md: one line starting with {prefix!r}"
    return shlex.split(lines[0], comments=True)


# --------------------------------------------------------------------------------------------- the files


def test_both_cluster_files_are_what_cluster_files_py_writes() -> None:
    rendered = cluster_files().render()
    assert set(rendered) == {"cluster.yaml", "cluster-onprem.yaml"}
    for name, text in rendered.items():
        assert (SWEEPS / name).read_text() == text, f"sweeps/{name} differs: run python sweeps/cluster_files.py"
    check = subprocess.run(
        [sys.executable, str(SWEEPS / "cluster_files.py"), "--check"], capture_output=True, text=True
    )
    assert check.returncode == 0, check.stdout + check.stderr


def test_both_cluster_files_pass_rays_own_validation() -> None:
    from ray.autoscaler._private.util import prepare_config, validate_config

    for name in ("cluster.yaml", "cluster-onprem.yaml"):
        config = load(name)
        validate_config(prepare_config(copy.deepcopy(config)))
        with pytest.raises(Exception, match="setup_comands"):  # a misspelt key is not silently ignored
            validate_config(prepare_config({**copy.deepcopy(config), "setup_comands": []}))
    onprem = prepare_config(load("cluster-onprem.yaml"))
    assert onprem["provider"]["type"] == "local" and {"head_ip", "worker_ips"} <= set(onprem["provider"])
    assert set(onprem["auth"]) == {"ssh_user", "ssh_private_key"}
    assert onprem["available_node_types"]["local.cluster.node"]["max_workers"] == len(onprem["provider"]["worker_ips"])


def test_the_two_files_share_token_setup_and_start_commands() -> None:
    aws, onprem, gen = load("cluster.yaml"), load("cluster-onprem.yaml"), cluster_files()
    for key in ("head_start_ray_commands", "worker_start_ray_commands", "rsync_exclude", "rsync_filter"):
        assert aws[key] == onprem[key], key
    assert aws["head_start_ray_commands"] == gen.HEAD_START and aws["worker_start_ray_commands"] == gen.WORKER_START
    assert aws["setup_commands"] == gen.AUTH_SETUP + gen.CHECK_SETUP
    assert onprem["setup_commands"] == gen.AUTH_SETUP + gen.VENV_PATH + gen.VENV_INSTALL + gen.CHECK_SETUP
    for config in (aws, onprem):
        assert config["file_mounts"]["~/.ray/auth_token"] == "~/.ray/auth_token"  # the cluster's token everywhere
        assert "RAY_AUTH_MODE=token" in " ".join(config["setup_commands"])
        head = " ".join(config["head_start_ray_commands"])
        assert "--num-gpus" not in head and "--dashboard-host" not in head  # GPUs detected; dashboard on 127.0.0.1
    # The on-prem venv: torch pinned as `make setup` pins it, the project editable from the synced folder.
    pins = re.findall(r"torch==[\d.]+ torchvision==[\d.]+", (ROOT / "Makefile").read_text())
    assert pins and pins[0] in " ".join(onprem["setup_commands"])
    assert all(
        Path(ROOT / local).exists() for remote, local in onprem["file_mounts"].items() if remote != "~/.ray/auth_token"
    )
    assert {"~/pico-dist/pico_dist", "~/pico-dist/configs", "~/pico-dist/pyproject.toml"} <= set(onprem["file_mounts"])


def test_the_docs_submit_line_runs_the_smoke_grid_on_the_onprem_cluster() -> None:
    command = docs_submit_command()
    assert command[:5] == ["ray", "submit", "sweeps/cluster-onprem.yaml", "sweeps/ablation.py", "--"]
    args = command[5:]
    assert "--smoke" in args and args[args.index("--address") + 1] == "auto"
    assert args[args.index("--tracking-uri") + 1].startswith("http") and "--data" in args


# ----------------------------------------------------------------------------------- as `ray submit` runs them


@pytest.fixture
def submitted_copy(tmp_path) -> Path:
    """sweeps/ablation.py copied away from the repository, as `ray submit` copies it to the head's home."""
    home = tmp_path / "head-home"
    home.mkdir()
    for name in ("ablation.py", "loss_weights.py"):
        shutil.copy(SWEEPS / name, home / name)
    return home


def _env_without_tracking() -> dict[str, str]:
    return {"MLFLOW_TRACKING_URI": "", "RAY_ADDRESS": "", **SWEEP_ENV}


def test_a_copied_script_imports_the_installed_package_and_refuses_a_cluster_without_a_tracking_server(
    submitted_copy,
) -> None:
    """`ray submit` runs `python ~/ablation.py`: a copy of the script, in another folder (no pico_dist beside it).
    On a cluster without a tracking URI it stops in one line before Ray starts."""
    for name in ("ablation.py", "loss_weights.py"):
        cmd = [sys.executable, str(submitted_copy / name), "--smoke", "--address", "auto"]
        proc = run_failing(cmd, submitted_copy, timeout=300, env=_env_without_tracking())
        assert proc.returncode == 1 and "ModuleNotFoundError" not in proc.stderr
        line = error_line(proc)
        assert line.startswith("error: --address: a sweep on a Ray cluster logs to an MLflow server"), line
        assert "--tracking-uri" in line and "--serve-tracking" in line
        assert not (submitted_copy / "runs").exists()  # refused before it wrote anything


def test_serve_tracking_with_a_server_uri_is_refused(submitted_copy) -> None:
    cmd = [sys.executable, str(submitted_copy / "ablation.py"), "--smoke", "--address", "auto", "--serve-tracking"]
    proc = run_failing([*cmd, "--tracking-uri", "http://127.0.0.1:9"], submitted_copy, env=_env_without_tracking())
    assert error_line(proc).startswith("error: --serve-tracking: the tracking URI http://127.0.0.1:9 is a server")


def test_default_configs_come_from_the_installed_packages_project(tmp_path) -> None:
    from pico_dist.sweep.cli import default_config

    assert default_config("smoke.yaml") == ROOT / "configs" / "smoke.yaml"  # this checkout's editable install
    image = tmp_path / "app"  # the image: the package in site-packages, configs beside the scripts
    (image / "configs").mkdir(parents=True)
    (image / "configs" / "paper.yaml").write_text("{}\n")
    site = tmp_path / "site-packages"
    assert default_config("paper.yaml", image, package_root=site) == image / "configs" / "paper.yaml"
    with pytest.raises(FileNotFoundError, match="pass --config"):
        default_config("paper.yaml", tmp_path / "home", package_root=site)


def test_cluster_tracking_rules() -> None:
    import argparse

    from pico_dist.sweep.cli import add_common_arguments, cluster_tracking_check

    parser = argparse.ArgumentParser()
    add_common_arguments(parser, default_name="x")
    env = {k: os.environ.pop(k) for k in ("MLFLOW_TRACKING_URI", "RAY_ADDRESS") if k in os.environ}
    try:
        cluster_tracking_check(parser.parse_args([]))  # here: the sweep serves ./mlflow.db, as before
        cluster_tracking_check(parser.parse_args(["--address", "auto", "--tracking-uri", "http://h:5000"]))
        cluster_tracking_check(parser.parse_args(["--address", "auto", "--serve-tracking"]))
        cluster_tracking_check(parser.parse_args(["--address", "h:6379", "--tracking-uri", "sqlite:////tmp/m.db"]))
        with pytest.raises(ValueError, match="--serve-tracking"):
            cluster_tracking_check(parser.parse_args(["--address", "auto"]))
        os.environ["RAY_ADDRESS"] = "h:6379"  # what a Ray job's driver has
        with pytest.raises(ValueError, match="--tracking-uri"):
            cluster_tracking_check(parser.parse_args([]))
        os.environ["MLFLOW_TRACKING_URI"] = "http://h:5000"
        cluster_tracking_check(parser.parse_args([]))
    finally:
        for k in ("MLFLOW_TRACKING_URI", "RAY_ADDRESS"):
            os.environ.pop(k, None)
        os.environ.update(env)


# --------------------------------------------------------------------------------------------- ray up / ray submit


def _shown(proc: subprocess.CompletedProcess, cmd: list[str]) -> str:
    return f"{' '.join(cmd)}: exit {proc.returncode}\n{proc.stdout[-6000:]}\n{proc.stderr[-4000:]}"


LOAD: dict[str, float] = {}  # this machine's 1-minute load average as each timed command started


def _driver_seconds(stdout: str, name: str) -> float | None:
    """The sweep's own wall time (its `sweep NAME: N trials in S s` line): Ray's start included when local."""
    found = re.search(rf"sweep {re.escape(name)}: \d+ trials in (\d+) s", stdout)
    return float(found.group(1)) if found else None


def _timed(cmd: list[str], log: Path, timeout: float, **kw) -> tuple[subprocess.CompletedProcess, float]:
    LOAD[log.stem] = round(os.getloadavg()[0], 1)
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL, **kw)
    seconds = time.perf_counter() - start
    log.write_text(f"$ {' '.join(cmd)}\nexit {proc.returncode} in {seconds:.1f} s\n{proc.stdout}\n{proc.stderr}")
    return proc, seconds


def _sweep_children(uri: str, parent_run_id: str):
    from mlflow import MlflowClient

    client = MlflowClient(uri)
    parent = client.get_run(parent_run_id)
    query = f"tags.mlflow.parentRunId = '{parent_run_id}'"
    return parent, client.search_runs([parent.info.experiment_id], query, max_results=100)


def _check_sweep(uri: str, sweep: Path) -> list[dict]:
    """The smoke grid's six trials finished, and its parent run with six finished children is in MLflow."""
    rows = json.loads((sweep / "trials.json").read_text())
    assert len(rows) == 6 and all(r["status"] == "TERMINATED" and r["error"] is None for r in rows), rows
    state = json.loads((sweep / "sweep.json").read_text())
    parent, children = _sweep_children(uri, state["parent_run_id"])
    assert parent.info.status == "FINISHED" and parent.data.tags["sweep"] == "true"
    assert len(children) == 6 and all(c.info.status == "FINISHED" for c in children), children
    presets = {c.data.params["loss.preset"] for c in children}
    assert presets == {"rt", "rt+seg", "rt+depth", "rt+seg+depth", "full", "full-soft"}
    assert all(c.data.tags["sweep_id"] == state["sweep_id"] for c in children)
    return rows


def _local_smoke_grid(base: Path, data: Path, logs: Path) -> dict[str, float | None]:
    """`python sweeps/ablation.py --smoke` on a local 2-CPU Ray with its own MLflow server and a fresh home: the
    times of the grid the cluster ran."""
    from servers import mlflow_server

    times: dict[str, float | None] = {}
    local_home, local_tmp = base / "local-home", base / "lr"
    local_home.mkdir()
    local_tmp.mkdir()
    with mlflow_server(base / "mlflow-local", "sqlite", None) as server:
        drop = ("RAY_ADDRESS", "RAY_AUTH_MODE", "RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH", "PICO_CACHE_DIR")
        local_env = {k: v for k, v in os.environ.items() if k not in drop}
        local_env.update(SWEEP_ENV, HOME=str(local_home), RAY_TMPDIR=str(local_tmp), OMP_NUM_THREADS="1")
        local = [sys.executable, str(SWEEPS / "ablation.py"), "--smoke", "--data", str(data), "--tracking-uri",
                 server.uri, "--out", str(base / "local-out")]  # fmt: skip
        proc, times["local_smoke_grid_s"] = _timed(local, logs / "local.log", 1500, cwd=local_home, env=local_env)
        assert proc.returncode == 0, _shown(proc, local)
        _check_sweep(server.uri, base / "local-out" / "smoke-ablation")
        times["local_grid_driver_s"] = _driver_seconds(proc.stdout, "smoke-ablation")
    return times


@pytest.mark.slow
@pytest.mark.timeout(3000)
def test_ray_up_and_ray_submit_run_the_smoke_grid_on_an_onprem_cluster_over_ssh_on_localhost(
    synth_root, shared_mlflow, tmp_path
) -> None:
    """`ray up -y` the on-prem cluster file with head_ip 127.0.0.1 (a throwaway user over a private sshd), the
    `ray submit … --smoke` line of docs/sweeps.md against a copy of the session's data set in a folder that user
    reads and the session's MLflow server, the parent run and its six children checked there, then `ray down -y` +
    `ray stop`: no process of the user or of the sshd is left. With RAY_SUBMIT_RESULTS set
    (benchmarks/results/ray_submit.json), the same grid then runs here (`python sweeps/ablation.py --smoke`), for
    its time."""
    import onprem_cluster
    import psutil

    reason = onprem_cluster.requirements()
    if reason:
        pytest.skip(reason)
    base = Path(tempfile.mkdtemp(prefix="pr", dir="/tmp"))  # short: Ray's socket paths live under it
    times: dict[str, float | int | None] = {}
    try:
        data = Path(shutil.copytree(synth_root, base / "data"))  # pytest's own folders are the test runner's only
        server = shared_mlflow
        with onprem_cluster.LocalhostNode(base) as node:
            launcher_home = base / "launcher-home"
            launcher_home.mkdir()
            env = node.launcher_env(launcher_home)
            ray = str(BIN / "ray")
            env["PATH"] = f"{BIN}{os.pathsep}{env.get('PATH', '')}"
            token = subprocess.run([ray, "get-auth-token", "--generate"], env=env, capture_output=True, text=True)
            assert token.returncode == 0 and (launcher_home / ".ray" / "auth_token").is_file(), token.stderr

            install = cluster_files().VENV_INSTALL
            cluster, changes = node.cluster_file(SWEEPS / "cluster-onprem.yaml", base / "cluster.yaml",
                                                 Path(sys.prefix), install)  # fmt: skip
            print("the test's cluster file differs from sweeps/cluster-onprem.yaml in:", *changes, sep="\n  ")

            up = [ray, "up", "-y", str(cluster)]
            proc, times["ray_up_s"] = _timed(up, tmp_path / "ray-up.log", 900, cwd=ROOT, env=env)
            assert proc.returncode == 0, _shown(proc, up)
            assert (node.home / "pico-dist" / "pyproject.toml").is_file()  # the file mounts reached the head
            assert (node.home / ".ray" / "auth_token").read_text() == (
                launcher_home / ".ray" / "auth_token"
            ).read_text()
            status = node.as_user("ray status")
            assert status.returncode == 0 and "local.cluster.node" in status.stdout, status.stdout + status.stderr

            documented = docs_submit_command()
            args = documented[5:]
            args[args.index("--data") + 1] = str(data)
            args[args.index("--tracking-uri") + 1] = server.uri
            submit = [ray, "submit", str(cluster), documented[3], "--", *args]
            proc, times["submitted_smoke_grid_s"] = _timed(submit, tmp_path / "ray-submit.log", 1500, cwd=ROOT, env=env)
            assert proc.returncode == 0, _shown(proc, submit)
            rows = _check_sweep(server.uri, node.home / "runs" / "sweeps" / "smoke-ablation")
            assert len({r["trial_id"] for r in rows}) == 6
            times["submitted_grid_driver_s"] = _driver_seconds(proc.stdout, "smoke-ablation")

            down = [ray, "down", "-y", str(cluster)]
            proc, times["ray_down_s"] = _timed(down, tmp_path / "ray-down.log", 300, cwd=ROOT, env=env)
            assert proc.returncode == 0, _shown(proc, down)
            after_down = node.wait_for_no_user_processes(timeout_s=20)
            stop = node.as_user("ray stop")
            assert stop.returncode == 0, stop.stdout + stop.stderr
            node.close_control_connections(node.cluster_name)
            left = node.wait_for_no_user_processes(timeout_s=60)
            assert not left, f"processes of the cluster's user left after ray down + ray stop: {left}"
            sshd_pids = [p.pid for p in node.sshd_processes()]
        assert not node.leftovers, node.leftovers
        assert sshd_pids and not any(psutil.pid_exists(pid) for pid in sshd_pids), "the test's sshd is still running"
        assert not onprem_cluster.port_taken(onprem_cluster.SSH_PORT)
        times["user_processes_left_after_ray_down"] = len(after_down)

        # The same grid here, for comparison, only when the times are kept: it measures (test_sweeps.py tests it).
        if os.environ.get("RAY_SUBMIT_RESULTS"):
            times.update(_local_smoke_grid(base, data, tmp_path))
    finally:
        shutil.rmtree(base, ignore_errors=True)
    result = {
        "what": "ray up of sweeps/cluster-onprem.yaml (head 127.0.0.1 over SSH, no workers), the smoke ray submit "
        "of docs/sweeps.md (6 presets x LND x 1 seed), and the same grid run locally (python sweeps/ablation.py "
        "--smoke)",
        "machine": f"{os.uname().machine}, {os.cpu_count()} CPUs",
        **{k: round(v, 1) if isinstance(v, float) else v for k, v in times.items()},
        "load_average_1min_at_start": dict(LOAD),
        "note": "ray_up_s: SSH, file mounts, setup commands (the venv linked, not pip-installed), ray start --head; "
        "submitted_smoke_grid_s: the whole `ray submit` (script sync, SSH, driver, 6 trials, report) on the running "
        "cluster; local_smoke_grid_s: `python sweeps/ablation.py --smoke`, which starts its own 2-CPU Ray first",
    }
    print(json.dumps(result, indent=1))
    (tmp_path / "ray_submit.json").write_text(json.dumps(result, indent=1) + "\n")
    if os.environ.get("RAY_SUBMIT_RESULTS"):  # where the times are kept (benchmarks/results/ray_submit.json)
        Path(os.environ["RAY_SUBMIT_RESULTS"]).write_text(json.dumps(result, indent=2) + "\n")
