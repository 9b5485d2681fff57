"""A sweep that outlives its driver: `sweeps/ablation.py --smoke` (four of its presets) SIGKILLed mid-grid (the
driver, not a trial), its orphans cleaned up, then the same command with ``--resume``. Real Ray (a Ray temp dir of
the test's own, so that another Ray on this machine is never touched), a real MLflow server on PostgreSQL, nothing
mocked.

The driver runs in a process group of its own; the processes "of the sweep" are those of that group and those whose
environment names the test's ``RAY_TMPDIR`` (Ray's workers retitle themselves, so their command lines say little).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from helpers import RAY_GROUP, REPORT_FILES, ROOT

from pico_dist.sweep.trial import DONE_MARKER, read_attempt_events

pytestmark = pytest.mark.xdist_group(RAY_GROUP)

pytest.importorskip("ray")
psutil = pytest.importorskip("psutil")

SWEEP_ENV = {"RAY_DEDUP_LOGS": "0", "TQDM_DISABLE": "1", "PYTHONUNBUFFERED": "1", "RAY_USAGE_STATS_ENABLED": "0"}
#: Four of the smoke grid's six presets (rt, the baseline of the report's deltas, among them): with two trials at a
#: time, enough for a kill with trials done, one mid-run and one in its first epoch, and a resume with work left.
PRESETS = ("rt", "rt+seg", "full", "full-soft")
N_TRIALS = len(PRESETS)


def sweep_cmd(data: Path, out: Path, *args: str) -> list[str]:
    """`sweeps/ablation.py --smoke` as tests/test_sweeps.py runs it."""
    return [sys.executable, str(ROOT / "sweeps" / "ablation.py"), "--data", str(data), "--out", str(out), *args]


def trial_dirs(sweep_dir: Path) -> list[Path]:
    return sorted((sweep_dir / "trials").iterdir()) if (sweep_dir / "trials").is_dir() else []


def events(trial_dir: Path) -> list[dict]:
    return read_attempt_events(trial_dir)


def kinds_of(trial_dir: Path) -> list[str]:
    return [e["event"] for e in events(trial_dir)]


def done_trials(sweep_dir: Path) -> list[str]:
    return [d.name for d in trial_dirs(sweep_dir) if (d / DONE_MARKER).is_file()]


def wait_for(predicate, timeout_s: float, what: str, log: Path | None = None) -> None:
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        if predicate():
            return
        time.sleep(0.5)
    tail = log.read_text()[-4000:] if log is not None and log.is_file() else ""
    raise TimeoutError(f"waited {timeout_s:.0f} s for {what}\n{tail}")


# ------------------------------------------------------------------------------------ the sweep's processes


class Sweep:
    """`sweeps/ablation.py` started in a process group of its own with a Ray temp dir of its own, its output in
    ``log``; `processes` are the ones that belong to it (the group's, and any whose environment names the Ray
    temp dir)."""

    def __init__(self, cmd: list[str], cwd: Path, log: Path, env: dict[str, str], ray_tmp: str):
        self.ray_tmp, self.log = ray_tmp, log
        self._out = open(log, "w")  # noqa: SIM115 - closed in wait()/cleanup()
        env = {**env, "RAY_TMPDIR": ray_tmp, "OMP_NUM_THREADS": "1"}
        self.proc = subprocess.Popen(
            cmd, cwd=cwd, stdout=self._out, stderr=subprocess.STDOUT, env=env, start_new_session=True
        )
        self.pgid = self.proc.pid

    def processes(self) -> list:
        me, found = os.getpid(), []
        for p in psutil.process_iter():
            if p.pid == me:
                continue
            try:
                if p.status() == psutil.STATUS_ZOMBIE:
                    continue
                if os.getpgid(p.pid) == self.pgid or p.environ().get("RAY_TMPDIR") == self.ray_tmp:
                    found.append(p)
            except (psutil.Error, OSError):
                continue
        return found

    def tail(self, chars: int = 4000) -> str:
        self._out.flush()
        return self.log.read_text()[-chars:]

    def wait(self, timeout_s: float) -> int:
        try:
            return self.proc.wait(timeout=timeout_s)
        finally:
            self._out.close()

    def cleanup(self, grace_s: float = 0.0) -> list[str]:
        """Kill what is left of the sweep (after ``grace_s`` for it to go by itself); returns what was left."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self._out.close()
        deadline = time.time() + grace_s
        left = self.processes()
        while left and time.time() < deadline:
            time.sleep(0.5)
            left = self.processes()
        names = []
        for p in left:
            with contextlib.suppress(psutil.Error):
                names.append(" ".join(p.cmdline())[:120] or p.name())
                p.kill()
        psutil.wait_procs(left, timeout=30)
        return names


@pytest.fixture
def ray_tmp():
    """A short Ray temp dir of the test's own (Ray's socket paths must stay under 107 characters)."""
    path = tempfile.mkdtemp(prefix="rk-", dir="/tmp")
    yield path
    shutil.rmtree(path, ignore_errors=True)


def cmdline(p) -> list[str]:
    try:
        return p.cmdline()
    except psutil.Error:
        return []


def plain_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("MLFLOW_TRACKING_URI", "RAY_ADDRESS")}
    return {**env, **SWEEP_ENV, **extra}


# ------------------------------------------------------------------------------------ the test


@pytest.mark.slow
def test_a_sweep_whose_driver_is_killed_mid_grid_resumes_to_the_same_report(
    synth_root, tmp_path, shared_mlflow, mlflow_experiment, ray_tmp
) -> None:
    """SIGKILL the smoke grid's driver once about half its trials are done, clean up its orphans, run it again with
    --resume: every trial finishes once, no epoch is trained twice, one MLflow child run per trial under one parent,
    and the report is the one an uninterrupted sweep writes."""
    from mlflow import MlflowClient
    from mlflow.entities import ViewType

    uri = shared_mlflow.uri  # the session's server; the sweep logs to an experiment of its own
    out = tmp_path / "sweeps"
    sweep = out / "smoke-ablation"
    cmd = sweep_cmd(synth_root, out, "--smoke", "--presets", *PRESETS, "--experiment", mlflow_experiment)
    env = plain_env(MLFLOW_TRACKING_URI=uri)
    started = time.perf_counter()

    def half_done() -> bool:
        """A trial done, one that has trained an epoch but not finished (it resumes from its checkpoint) and one
        still in its first (it starts again from epoch 0); else 2 done and one mid-run; else 3 done."""
        done = done_trials(sweep)
        running = [kinds_of(d) for d in trial_dirs(sweep) if d.name not in done]
        mid_run = any("epoch" in k for k in running)
        first_epoch = any("start" in k and "epoch" not in k for k in running)
        n = len(done)
        return (n >= 1 and mid_run and first_epoch) or (n >= 2 and mid_run) or n >= 3 or first.proc.poll() is not None

    first = Sweep(cmd, tmp_path, tmp_path / "first.log", env, ray_tmp)
    try:
        wait_for(half_done, 900, "about half the trials to finish", first.log)
        assert first.proc.poll() is None, f"the sweep ended before it was killed\n{first.tail()}"
        os.kill(first.proc.pid, signal.SIGKILL)  # the driver: sweeps/ablation.py itself
        first.proc.wait()
        killed_s = time.perf_counter() - started
    finally:
        left_over = first.cleanup(grace_s=10)
    at_kill = {d.name: events(d) for d in trial_dirs(sweep)}
    done_at_kill = {t for t, ev in at_kill.items() if any(e["event"] == "done" for e in ev)}
    mid_run = {t for t, ev in at_kill.items() if t not in done_at_kill and any(e["event"] == "epoch" for e in ev)}
    first_epoch = {t for t, ev in at_kill.items() if [e["event"] for e in ev] == ["start"]}
    assert 1 <= len(done_at_kill) < N_TRIALS, at_kill
    assert not first.processes(), "processes of the killed sweep are still running"
    state = json.loads((sweep / "sweep.json").read_text())
    assert state["parent_run_id"] and state["sweep_id"]

    second = Sweep([*cmd, "--resume"], tmp_path, tmp_path / "resume.log", env, ray_tmp)
    try:
        rc = second.wait(timeout_s=900)
    finally:
        second.cleanup()
    log = (tmp_path / "resume.log").read_text()
    assert rc == 0, log[-6000:]
    assert f"sweep smoke-ablation: all {N_TRIALS} trials finished" in log, log[-3000:]
    total_s = time.perf_counter() - started

    # ---- every trial finished once, no epoch trained twice
    rows = json.loads((sweep / "trials.json").read_text())
    assert len(rows) == N_TRIALS and all(r["status"] == "TERMINATED" and r["error"] is None for r in rows), rows
    assert {r["params"]["loss.preset"] for r in rows} == set(PRESETS)
    ids = sorted(d.name for d in trial_dirs(sweep))
    assert sorted(r["trial_id"] for r in rows) == ids and len(ids) == N_TRIALS
    resumed = []
    for trial in trial_dirs(sweep):
        ev = events(trial)
        kinds = [e["event"] for e in ev]
        epochs = [e["epoch"] for e in ev if e["event"] == "epoch"]
        assert epochs == [0, 1], f"{trial.name}: epochs trained {epochs} ({kinds})"  # each once, in order
        assert kinds.count("done") == 1, f"{trial.name}: {kinds}"  # trained to its end (and evaluated) once
        done_at = kinds.index("done")
        assert set(kinds[done_at + 1 :]) <= {"skipped"}, f"{trial.name}: ran again after it finished: {kinds}"
        for i, e in enumerate(ev):  # an attempt after one that trained an epoch continues from its checkpoint
            if e["event"] == "start" and "epoch" in kinds[:i]:
                assert e["resumed_from_checkpoint"], f"{trial.name}: restarted from epoch 0: {ev}"
                resumed.append(trial.name)
        history = json.loads((trial / "history.json").read_text())
        assert [h["epoch"] for h in history] == [0, 1]
    assert set(ids) - done_at_kill, "the resumed sweep had nothing left to run"
    assert mid_run <= set(resumed), (mid_run, resumed)  # those killed mid-run continued from their checkpoint

    # ---- MLflow: one parent, one child per trial, nothing left RUNNING
    client = MlflowClient(uri)
    exp = client.get_experiment_by_name(mlflow_experiment)
    everything = client.search_runs([exp.experiment_id], "", run_view_type=ViewType.ALL, max_results=1000)
    parents = [r for r in everything if r.data.tags.get("sweep") == "true"]
    assert [p.info.run_id for p in parents] == [state["parent_run_id"]], [p.info.run_id for p in parents]
    parent = parents[0]
    assert parent.info.status == "FINISHED" and parent.data.tags["sweep_id"] == state["sweep_id"]
    children = [r for r in everything if r.data.tags.get("mlflow.parentRunId") == parent.info.run_id]
    assert len(everything) == 1 + len(children), "runs outside the sweep's parent"
    assert not [c.info.run_id for c in everything if c.info.status == "RUNNING"], "runs left RUNNING"
    active = [c for c in children if c.info.lifecycle_stage == "active"]
    superseded = [c for c in children if c.info.lifecycle_stage == "deleted"]
    assert sorted(c.data.tags["trial_id"] for c in active) == ids, [c.data.tags for c in active]
    assert all(c.info.status == "KILLED" and "superseded" in c.data.tags for c in superseded)
    assert {c.data.tags["trial_id"] for c in superseded} <= first_epoch  # killed in epoch 0, so started again
    for child in active:
        assert child.info.status == "FINISHED" and child.data.tags["sweep_id"] == state["sweep_id"]
        history = client.get_metric_history(child.info.run_id, "val/rot_error_deg")
        assert [m.step for m in history] == [0, 1], (child.data.tags["trial_id"], [m.step for m in history])
        assert "test/LND/rot_error_sym_deg" in child.data.metrics
    logged = {f.path for f in client.list_artifacts(parent.info.run_id, "report")}
    assert {f"report/{name}" for name in REPORT_FILES} <= logged

    # ---- the report of an uninterrupted sweep: the same files, rows and columns
    for name in REPORT_FILES:
        assert (sweep / name).is_file() and (sweep / name).stat().st_size > 0, name
    md = (sweep / "ablation.md").read_text()
    assert "± " in md and "published" in md and "Δrot vs rt" in md
    records = json.loads((sweep / "ablation_records.json").read_text())
    assert sorted(r["preset"] for r in records) == sorted(PRESETS)
    assert all(r["status"] == "TERMINATED" and r["metrics"]["LND"] and r["frames"]["mask"] for r in records)
    for r in rows:  # a trial run again after it finished reports what it finished with
        finished = json.loads((sweep / "trials" / r["trial_id"] / DONE_MARKER).read_text())["metrics"]
        assert {k: r["metrics"].get(k) for k in finished} == finished, r["trial_id"]
    shape = {k for k in rows[0]["metrics"] if k.startswith(("test/", "test_mask/", "baseline/"))}
    assert shape and all({k for k in r["metrics"] if k.startswith(("test/", "test_mask/", "baseline/"))} == shape
                         for r in rows)  # fmt: skip
    rebuilt = tmp_path / "rebuilt"  # the report again, from MLflow alone: the same trials, metrics and frames
    report_cmd = [sys.executable, str(ROOT / "sweeps" / "report.py"), "--experiment", mlflow_experiment]
    proc = subprocess.run(
        [*report_cmd, "--tracking-uri", uri, "--out", str(rebuilt)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        env=plain_env(),
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (rebuilt / "ablation.md").read_text() == md
    assert (rebuilt / "ablation.csv").read_text() == (sweep / "ablation.csv").read_text()
    print(
        f"killed after {killed_s:.0f} s with {len(done_at_kill)} of {N_TRIALS} trials done, {sorted(mid_run)} mid-run,"
        f" {sorted(first_epoch)} in their first epoch;"
        f" resumed from a checkpoint: {sorted(set(resumed))};"
        f" {len(superseded)} superseded child run(s); left by the killed driver: {left_over}; total {total_s:.0f} s"
    )


@pytest.mark.slow
def test_the_sweeps_own_mlflow_server_does_not_outlive_its_killed_driver(synth_root, tmp_path, ray_tmp) -> None:
    """Without a tracking server the sweep serves its sqlite store itself; SIGKILL its driver and that server (and
    every process under it) goes too, within seconds, and the port is free again. No MLflow job-runner processes
    are started for it."""
    import requests

    out = tmp_path / "sweeps"
    store = f"sqlite:///{tmp_path / 'mlflow.db'}"
    cmd = sweep_cmd(synth_root, out, "--smoke", "--presets", "rt", "--tracking-uri", store)
    sweep = out / "smoke-ablation"
    run = Sweep(cmd, tmp_path, tmp_path / "sweep.log", plain_env(), ray_tmp)
    try:

        def serving() -> bool:
            if run.proc.poll() is not None:
                raise AssertionError(f"the sweep ended early\n{run.tail()}")
            try:
                uri = json.loads((sweep / "sweep.json").read_text()).get("tracking_uri")
            except (OSError, ValueError):
                return False
            return bool(uri)  # written once Ray is up and the parent run exists, before the trials start

        wait_for(serving, 600, "the sweep's server, Ray and parent run", run.log)
        uri = json.loads((sweep / "sweep.json").read_text())["tracking_uri"]
        port = uri.rsplit(":", 1)[1]
        servers = [p for p in run.processes() if {"server", "--port", port} <= set(cmdline(p))]
        assert len(servers) == 1, [cmdline(p) for p in run.processes()]
        tree = [servers[0], *servers[0].children(recursive=True)]
        assert not [p for p in tree if "huey.bin.huey_consumer" in cmdline(p)], "MLflow job runners started"
        assert requests.get(f"{uri}/health", timeout=5).status_code == 200
        os.kill(run.proc.pid, signal.SIGKILL)
        run.proc.wait()

        def server_gone() -> bool:
            return not [p for p in tree if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]

        wait_for(server_gone, 30, "the killed driver's MLflow server to stop")
        with pytest.raises(requests.ConnectionError):
            requests.get(f"{uri}/health", timeout=5)
    finally:
        run.cleanup(grace_s=5)
