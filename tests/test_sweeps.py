"""Ray Tune sweeps for real: a local Ray (and a two-node cluster on localhost), a real MLflow server, trials that
are stopped, killed and resumed. Nothing is mocked."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from helpers import BIN, RAY_GROUP, ROOT, free_port, run

from pico_dist.io import atomic_link, atomic_write
from pico_dist.sweep.space import ablation_space, loss_weight_space, parse_objective, trial_label
from pico_dist.sweep.trial import BEST_IS_LAST, checkpoint_to_report, restore_checkpoint_folder

SWEEP_ENV = {"RAY_DEDUP_LOGS": "0", "TQDM_DISABLE": "1", "PYTHONUNBUFFERED": "1", "RAY_USAGE_STATS_ENABLED": "0"}


def sweep_cmd(script: str, data: Path, out: Path, *args: str) -> list[str]:
    return [sys.executable, str(ROOT / "sweeps" / script), "--data", str(data), "--out", str(out), *args]


def trials_of(sweep_dir: Path) -> list[dict]:
    return json.loads((sweep_dir / "trials.json").read_text())


def trial_dirs(sweep_dir: Path) -> list[Path]:
    return sorted((sweep_dir / "trials").iterdir()) if (sweep_dir / "trials").is_dir() else []


@pytest.fixture
def mlflow_uri(shared_mlflow) -> str:
    """A real MLflow server on PostgreSQL, the store of docker/ and k8s/ (many trials write to it at once), shared
    by the session's tests: each sweep logs to its own experiment (`mlflow_experiment`)."""
    return shared_mlflow.uri


# --------------------------------------------------------------------------------------------- unit


def test_a_checkpoint_whose_best_is_its_last_reaches_tune_once_and_comes_back_whole(tmp_path) -> None:
    ckpt = tmp_path / "trial" / "checkpoints"
    atomic_write(ckpt / "last.pt", lambda f: f.write(b"epoch 3"))
    atomic_write(ckpt / "best.pt", lambda f: f.write(b"epoch 1"))
    assert checkpoint_to_report(ckpt) == ckpt  # two different files: sent as they are
    atomic_link(ckpt / "last.pt", ckpt / "best.pt")  # epoch 3 improved
    staged = checkpoint_to_report(ckpt)
    assert staged != ckpt and sorted(p.name for p in staged.iterdir()) == [BEST_IS_LAST, "last.pt"]
    restored = tmp_path / "other-node" / "checkpoints"
    restore_checkpoint_folder(staged, restored)
    assert sorted(p.name for p in restored.iterdir()) == ["best.pt", "last.pt"]
    assert (restored / "best.pt").read_bytes() == (restored / "last.pt").read_bytes() == b"epoch 3"


def test_ablation_space_is_the_grid_of_dotted_keys() -> None:
    space = ablation_space(["rt", "full"], ["LND", "MBF"], [0, 1, 2])
    assert set(space) == {"loss.preset", "data.tool", "train.seed"}
    assert space["loss.preset"] == {"grid_search": ["rt", "full"]}
    with pytest.raises(ValueError, match="unknown preset"):
        ablation_space(["rt", "nope"], ["LND"], [0])


def test_loss_weight_space_and_objectives() -> None:
    space = loss_weight_space(0.1, 10.0)
    assert space["loss.preset"] == "full"
    assert {k for k in space if k.startswith("loss.weights.")} == {
        f"loss.weights.{t}"
        for t in ("rotation", "translation_xy", "translation_z", "seg", "depth", "points", "projection")
    }
    with pytest.raises(ValueError, match="0 < low < high"):
        loss_weight_space(1.0, 0.5)
    assert parse_objective("rot+trans") == {"val/rot_error_deg": 1.0, "val/trans_error_mm": 1.0}
    assert parse_objective("val/rot_error_deg+0.5*val/trans_error_mm") == {
        "val/rot_error_deg": 1.0,
        "val/trans_error_mm": 0.5,
    }
    with pytest.raises(ValueError, match="not a logged"):
        parse_objective("rotation")
    assert trial_label({"loss.preset": "rt", "data.tool": "LND", "train.seed": 2}) == "rt-LND-s2"


# --------------------------------------------------------------------------------------------- end to end


@pytest.mark.slow
@pytest.mark.xdist_group(RAY_GROUP)
def test_smoke_ablation_sweep_logs_a_parent_and_six_children(
    synth_root, tmp_path, mlflow_uri, mlflow_experiment
) -> None:
    """`python sweeps/ablation.py --smoke` (what CI runs): 6 presets x LND x 1 seed on a local 2-CPU Ray, through a
    real MLflow server; the report is written and logged to the parent run."""
    from mlflow import MlflowClient

    out = tmp_path / "sweeps"
    tracking = ("--tracking-uri", mlflow_uri, "--experiment", mlflow_experiment)
    run(sweep_cmd("ablation.py", synth_root, out, "--smoke", *tracking), tmp_path, env=SWEEP_ENV)
    sweep = out / "smoke-ablation"
    rows = trials_of(sweep)
    assert len(rows) == 6 and all(r["status"] == "TERMINATED" and r["error"] is None for r in rows), rows
    assert {r["params"]["loss.preset"] for r in rows} == {
        "rt",
        "rt+seg",
        "rt+depth",
        "rt+seg+depth",
        "full",
        "full-soft",
    }
    md = (sweep / "ablation.md").read_text()
    assert "± " in md and "published" in md and "Δrot vs rt" in md
    assert (sweep / "ablation.png").stat().st_size > 0 and (sweep / "ablation.csv").is_file()

    client = MlflowClient(mlflow_uri)
    state = json.loads((sweep / "sweep.json").read_text())
    parent = client.get_run(state["parent_run_id"])
    assert parent.info.status == "FINISHED" and parent.data.tags["sweep"] == "true"
    children = client.search_runs(
        [parent.info.experiment_id], f"tags.mlflow.parentRunId = '{parent.info.run_id}'", max_results=100
    )
    assert len(children) == 6
    for child in children:
        p = child.data.params
        assert p["loss.preset"] in md and p["data.tool"] == "LND" and p["train.seed"] == "0"
        assert child.data.tags["sweep_id"] == state["sweep_id"] and child.info.status == "FINISHED"
        history = client.get_metric_history(child.info.run_id, "val/rot_error_deg")
        assert [m.step for m in history] == [0, 1]  # one value per epoch of the smoke config
        assert "test/LND/rot_error_sym_deg" in child.data.metrics
    logged = {f.path for f in client.list_artifacts(parent.info.run_id, "report")}
    assert {"report/ablation.md", "report/ablation.csv", "report/ablation.png"} <= logged

    rebuilt = tmp_path / "rebuilt"  # the report again, from MLflow alone
    report_cmd = [sys.executable, str(ROOT / "sweeps" / "report.py"), "--experiment", mlflow_experiment]
    run([*report_cmd, "--tracking-uri", mlflow_uri, "--out", str(rebuilt)], tmp_path, env=SWEEP_ENV)
    assert (rebuilt / "ablation.md").read_text() == md


@pytest.mark.slow
def test_smoke_loss_weight_search_writes_a_config_train_py_takes(
    synth_root, tmp_path, mlflow_uri, mlflow_experiment
) -> None:
    """TPE through Tune with ASHA, one trial at a time: every trial runs (a stopped one frees its CPU for the next),
    and the best weights come out as a config file that train.py loads."""
    out = tmp_path / "sweeps"
    cmd = sweep_cmd("loss_weights.py", synth_root, out, "--smoke", "--trials", "3", "--max-concurrent", "1")
    tracking = ["--tracking-uri", mlflow_uri, "--experiment", mlflow_experiment]
    run([*cmd, *tracking, "--grace-epochs", "1"], tmp_path, env=SWEEP_ENV)
    sweep = out / "smoke-loss-weights"
    rows = trials_of(sweep)
    assert len(rows) == 3 and all(r["error"] is None for r in rows)
    best = yaml.safe_load((sweep / "best_loss_weights.yaml").read_text())
    searched = [r["params"] for r in rows]
    assert any(best["loss"]["weights"] == {k.removeprefix("loss.weights."): v for k, v in p.items() if "weights" in k}
               for p in searched)  # fmt: skip
    from pico_dist.train.config import load_config

    cfg = load_config(sweep / "best_loss_weights.yaml")
    assert cfg.loss.resolved_weights["rotation"] == pytest.approx(best["loss"]["weights"]["rotation"])


@pytest.mark.slow
def test_stopped_distributed_trials_free_their_workers(synth_root, tmp_path, mlflow_uri, mlflow_experiment) -> None:
    """Trials of 2 Ray Train workers (gloo on the CPU) that Tune stops after their first epoch: the next trial
    still starts, so the stopped trial's workers were released."""
    from pico_dist.sweep.driver import SweepOptions, run_sweep, tune_statuses

    opts = SweepOptions(
        name="stop",
        config=str(ROOT / "configs" / "smoke.yaml"),
        overrides=["train.epochs=3", "eval.at_end=false"],
        data_root=str(synth_root),
        out_root=str(tmp_path),
        num_cpus=2,
        gpus_per_trial=0.0,
        cpus_per_trial=0.5,
        max_concurrent=1,
        tracking_uri=mlflow_uri,
        experiment=mlflow_experiment,
        stop={"training_iteration": 1},
    )
    space = ablation_space(["rt", "rt+seg"], ["LND"], [0])
    result = run_sweep(opts, space, workers_per_trial=2)
    assert len(result.rows) == 2 and all(r.error is None for r in result.rows), result.rows
    assert tune_statuses(result.results) == ["TERMINATED", "TERMINATED"]  # this Ray still exposes them (rows_of)
    for r in result.rows:
        assert r.metrics["training_iteration"] == 1 and r.metrics["perf/samples_per_s"] > 0
    histories = [json.loads((d / "history.json").read_text()) for d in trial_dirs(result.sweep_dir)]
    assert len(histories) == 2 and all(len(h) >= 1 for h in histories)
    cfgs = [yaml.safe_load((d / "config.yaml").read_text()) for d in trial_dirs(result.sweep_dir)]
    assert sorted(c["loss"]["preset"] for c in cfgs) == ["rt", "rt+seg"]


@pytest.mark.slow
@pytest.mark.xdist_group(RAY_GROUP)
def test_trials_are_placed_on_both_nodes_of_a_two_node_cluster(
    synth_root, tmp_path, mlflow_uri, mlflow_experiment
) -> None:
    """`ray start --head` plus a second `ray start --address` with its own resources, on localhost; the sweep joins
    it with --address and its trials run on both nodes."""
    port = free_port()
    # HOME: its own ~/.ray with its own auth token, and token auth on for every node and the driver. Left unset,
    # the mode is whatever this process inherited: an earlier in-process ray.init() sets RAY_AUTH_MODE=token in
    # os.environ (Ray 2.60 enables token auth for new local clusters), and `ray start` then fails for want of
    # a token in this HOME.
    home = {
        "HOME": str(tmp_path),
        "PICO_CACHE_DIR": os.environ.get("PICO_CACHE_DIR", str(Path.home() / ".cache" / "pico_dist")),
        "RAY_AUTH_MODE": "token",
    }
    env = {**os.environ, **SWEEP_ENV, **home}
    ray = str(BIN / "ray")
    token = subprocess.run([ray, "get-auth-token", "--generate"], env=env, capture_output=True, text=True, timeout=60)
    assert token.returncode == 0 and (tmp_path / ".ray" / "auth_token").is_file(), token.stderr[-3000:]
    head = [
        ray,
        "start",
        "--head",
        f"--port={port}",
        "--num-cpus=1",
        "--include-dashboard=false",
        "--disable-usage-stats",
    ]
    worker = [ray, "start", f"--address=127.0.0.1:{port}", "--num-cpus=1", '--resources={"second_node": 1}']
    try:
        for cmd in (head, worker):
            proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
            shown = f"{' '.join(cmd)}: exit {proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
            assert proc.returncode == 0, shown
        out = tmp_path / "sweeps"
        args = ("train.epochs=1", "eval.at_end=false", "--address", f"127.0.0.1:{port}", "--presets", "rt", "rt+seg")
        cmd = sweep_cmd("ablation.py", synth_root, out, "--smoke", "--name", "two-nodes", *args)
        tracking = ["--tracking-uri", mlflow_uri, "--experiment", mlflow_experiment]
        run([*cmd, *tracking], tmp_path, env={**SWEEP_ENV, **home})
        nodes = {json.loads((d / "trial.json").read_text())["node_id"] for d in trial_dirs(out / "two-nodes")}
        assert len(nodes) == 2, nodes
    finally:
        stop_cluster(port)


def stop_cluster(port: int) -> None:
    """Stop the Ray processes of the cluster on ``port`` only (`ray stop` would stop every Ray on the machine,
    the in-process one of another test or another user's included): those whose command line names the port."""
    import psutil

    procs = []
    for proc in psutil.process_iter(["cmdline"]):
        cmdline = " ".join(proc.info["cmdline"] or [])
        if "ray" in cmdline and (f":{port}" in cmdline or f"port={port}" in cmdline or f"port {port}" in cmdline):
            procs.append(proc)
    procs += [child for proc in procs for child in _children(proc)]  # agents that retitle themselves `ray::…`
    for proc in procs:
        with contextlib.suppress(psutil.NoSuchProcess):
            proc.terminate()
    _, alive = psutil.wait_procs(procs, timeout=20)
    for proc in alive:
        with contextlib.suppress(psutil.NoSuchProcess):
            proc.kill()
    current = Path("/tmp/ray/ray_current_cluster")  # what `ray stop` also removes: it names the stopped cluster
    with contextlib.suppress(OSError):
        if current.read_text().strip().endswith(f":{port}"):
            current.unlink()


def _children(proc) -> list:
    import psutil

    try:
        return proc.children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def _wait_for(predicate, timeout_s: float, what: str) -> None:
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        if predicate():
            return
        time.sleep(0.5)
    raise TimeoutError(f"waited {timeout_s:.0f} s for {what}")


@pytest.mark.slow
def test_a_killed_trial_resumes_from_its_checkpoint_and_a_nan_trial_fails_for_good(
    synth_root, tmp_path, mlflow_uri, mlflow_experiment
) -> None:
    """SIGKILL a trial's process after its first epoch: Tune retries it (FailureConfig) and it resumes from its last
    checkpoint, not from epoch 0. A trial whose loss turns NaN is recorded as failed with its error; the sweep
    goes on and the report marks the cell."""
    out = tmp_path / "sweeps"
    cmd = [
        sys.executable,
        str(ROOT / "tests" / "sweep_faults.py"),
        str(synth_root),
        str(out),
        mlflow_uri,
        mlflow_experiment,
    ]
    log = open(tmp_path / "sweep.log", "w")  # noqa: SIM115
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT, env={**os.environ, **SWEEP_ENV})
    try:
        sweep = out / "faults"

        def first_trial_has_an_epoch() -> bool:
            dirs = trial_dirs(sweep)
            return bool(dirs) and (dirs[0] / "history.json").is_file()

        _wait_for(first_trial_has_an_epoch, 300, "the first trial's first epoch")
        victim = json.loads((trial_dirs(sweep)[0] / "trial.json").read_text())
        os.kill(victim["pid"], signal.SIGKILL)
        assert proc.wait(timeout=600) == 0, (tmp_path / "sweep.log").read_text()[-4000:]
    finally:
        if proc.poll() is None:
            proc.kill()
        log.close()
    rows = {r["params"]["loss.preset"]: r for r in trials_of(sweep)}
    killed = next(d for d in trial_dirs(sweep) if d.name == victim["trial_id"])
    retry = json.loads((killed / "trial.json").read_text())
    assert retry["pid"] != victim["pid"] and retry["resumed_from_checkpoint"]
    history = json.loads((killed / "history.json").read_text())
    assert [h["epoch"] for h in history] == [0, 1, 2, 3] and rows["rt"]["error"] is None
    assert rows["rt+seg"]["status"] == "ERROR" and "NonFiniteLossError" in rows["rt+seg"]["error"]
    md = (sweep / "ablation.md").read_text()
    assert "1 failed" in md and "NonFiniteLossError" in md


def test_cluster_yaml_passes_rays_own_validation() -> None:
    from ray.autoscaler._private.util import prepare_config, validate_config

    config = yaml.safe_load((ROOT / "sweeps" / "cluster.yaml").read_text())
    prepared = prepare_config(config)
    validate_config(prepared)
    workers = prepared["available_node_types"]["gpu_worker"]
    assert (
        workers["resources"]["GPU"] >= 1 and workers["min_workers"] <= workers["max_workers"] <= config["max_workers"]
    )
    assert ":" in config["docker"]["image"] and not config["docker"]["image"].endswith(":latest")
    broken = {**config, "max_wokers": 3}  # a typo is not silently ignored
    with pytest.raises(Exception, match="max_wokers"):
        validate_config(prepare_config(broken))
