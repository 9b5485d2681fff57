"""Runs that outlive their MLflow server, for real: a smoke training (6 epochs) logs to a real MLflow server on
PostgreSQL, the server is killed with SIGKILL after epoch 1, and either comes back on the same store after 20 s (the
run sends what it queued) or never does (the run writes its tracking outbox; `pico-dist tracking replay` sends it
later). Either way the run exits 0 and MLflow ends with every epoch of every metric exactly once. Nothing mocked.

MLflow's client retry budget is cut to about 2 s, as in the issue's report (with it a 20-s outage killed the run).
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
from helpers import smoke_command

from pico_dist.tracking.outbox import (
    FLUSH_TIMEOUT_ENV,
    OUTBOX_DIRNAME,
    REPLAY_COMMAND,
    Outbox,
    batch_record,
    replay,
    write_spool,
)
from pico_dist.tracking.server import MlflowServer, free_port

EPOCHS = 6
OUTAGE_S = 20.0
#: MLflow's retries cut to ~2 s (one retry, backoff factor 1); a 10-s answer timeout for a loaded machine.
CUT_RETRY_BUDGET = {
    "MLFLOW_HTTP_REQUEST_MAX_RETRIES": "1",
    "MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR": "1",
    "MLFLOW_HTTP_REQUEST_TIMEOUT": "10",
}


def start_training(data: Path, out: Path, uri: str, flush_timeout_s: float) -> tuple[subprocess.Popen, Path]:
    """The smoke run (``EPOCHS`` epochs, tracking on) logging to ``uri``; its output goes to ``out.parent/train.log``
    (a file, not a pipe: the run prints progress bars)."""
    env = {**os.environ, "MLFLOW_TRACKING_URI": uri, **CUT_RETRY_BUDGET, FLUSH_TIMEOUT_ENV: str(flush_timeout_s)}
    log = out.parent / "train.log"
    cmd = smoke_command(data, out, f"train.epochs={EPOCHS}", "tracking.enabled=true")
    with open(log, "w") as f:
        proc = subprocess.Popen(cmd, cwd=out.parent, env=env, stdout=f, stderr=subprocess.STDOUT, text=True)
    return proc, log


def wait_for_epoch(out: Path, epoch: int, proc: subprocess.Popen, log: Path, timeout_s: float = 600) -> None:
    """Until the run's history.json holds ``epoch`` (written right after the epoch's metrics were logged)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"training ended before epoch {epoch}: {log.read_text()[-3000:]}"
        try:
            if any(h["epoch"] == epoch for h in json.loads((out / "history.json").read_text())):
                return
        except (OSError, ValueError):
            pass  # not written yet, or being written
        time.sleep(0.2)
    raise AssertionError(f"no epoch {epoch} within {timeout_s:.0f} s: {log.read_text()[-3000:]}")


def kill_server(server: MlflowServer) -> None:
    """SIGKILL the MLflow server and the processes it started (its uvicorn workers hold the port), by their ids."""
    root = psutil.Process(server._proc.pid)
    procs = [*root.children(recursive=True), root]
    for p in procs:
        p.send_signal(signal.SIGKILL)
    psutil.wait_procs(procs, timeout=30)
    server._proc.wait(timeout=30)


def restart(server: MlflowServer) -> MlflowServer:
    """A new MLflow server on the killed one's store, artifacts and port."""
    return MlflowServer(server.root, port=server.port, backend_store_uri=server.backend_store_uri).start()


def finish(proc: subprocess.Popen, log: Path, timeout_s: float = 600) -> str:
    """The run's exit code must be 0; its output."""
    rc = proc.wait(timeout=timeout_s)
    text = log.read_text()
    assert rc == 0, text[-4000:]
    return text


def metric_rows(uri: str, out: Path) -> int:
    """The run's metric history in MLflow must hold every epoch of every metric the run logged exactly once (the test
    metrics once, at step ``EPOCHS``), its end (FINISHED), params and artifacts; returns the number of points."""
    from mlflow import MlflowClient

    client = MlflowClient(uri)
    run_id = json.loads((out / "summary.json").read_text())["run_id"]
    history = json.loads((out / "history.json").read_text())
    assert [h["epoch"] for h in history] == list(range(EPOCHS))
    keys = {k.replace("@", "_") for h in history for k, v in h.items() if k != "epoch" and not math.isnan(v)}
    run = client.get_run(run_id)
    assert keys <= run.data.metrics.keys(), sorted(keys - run.data.metrics.keys())
    rows = 0
    for key in run.data.metrics:
        steps = sorted(m.step for m in client.get_metric_history(run_id, key))
        assert steps == (list(range(EPOCHS)) if key in keys else [EPOCHS]), (key, steps)
        rows += len(steps)
    assert any(k.startswith("test/") for k in run.data.metrics)  # the evaluation after the epochs
    assert run.info.status == "FINISHED"
    assert run.data.params["train.epochs"] == str(EPOCHS) and run.data.tags["best_epoch"]
    assert {"summary.json", "history.json", "config.yaml"} <= {a.path for a in client.list_artifacts(run_id)}
    assert {"LND/TRAIN", "LND/TEST"} <= {d.dataset.name for d in run.inputs.dataset_inputs}
    return rows


@pytest.mark.slow
def test_a_run_outlives_its_server_killed_for_20_s(synth_root, tmp_path, mlflow_postgres) -> None:
    server, out = mlflow_postgres, tmp_path / "run"
    proc, log = start_training(synth_root, out, server.uri, flush_timeout_s=300)  # the run waits for the server
    back = None
    try:
        wait_for_epoch(out, 1, proc, log)
        kill_server(server)
        killed = time.monotonic()
        time.sleep(OUTAGE_S)
        back = restart(server)
        assert time.monotonic() - killed >= OUTAGE_S
        text = finish(proc, log)
        assert text.count("cannot take run") == 1 and "answers again" in text, text[-3000:]
        assert "Traceback" not in text and "refused" not in text, text[-3000:]
        assert not list((out / OUTBOX_DIRNAME).glob("*.jsonl"))  # all was sent: nothing left to replay
        metric_rows(back.uri, out)
    finally:
        if proc.poll() is None:
            proc.kill()
        if back is not None:
            back.stop()


@pytest.mark.slow
def test_a_run_whose_server_stays_down_writes_an_outbox_that_replays_once(
    synth_root, tmp_path, mlflow_postgres
) -> None:
    server, out = mlflow_postgres, tmp_path / "run"
    proc, log = start_training(synth_root, out, server.uri, flush_timeout_s=2)
    try:
        wait_for_epoch(out, 1, proc, log)
        kill_server(server)
        text = finish(proc, log)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert text.count("cannot take run") == 1 and "Traceback" not in text and "refused" not in text, text[-3000:]
    assert f"send them with: {REPLAY_COMMAND} {out / OUTBOX_DIRNAME}" in text, text[-3000:]
    assert list((out / OUTBOX_DIRNAME).glob("*.jsonl"))

    back = restart(server)
    try:
        replay = [sys.executable, "-m", "pico_dist", "tracking", "replay", str(out)]
        first = subprocess.run(replay, capture_output=True, text=True, timeout=300, cwd=tmp_path)
        sent = [line for line in first.stdout.splitlines() if line.startswith("sent ")]  # MLflow prints run links
        assert first.returncode == 0 and len(sent) == 1, first.stdout + first.stderr
        rows = metric_rows(back.uri, out)
        assert not list((out / OUTBOX_DIRNAME).glob("*.jsonl"))
        again = subprocess.run(replay, capture_output=True, text=True, timeout=300, cwd=tmp_path)
        assert again.returncode == 0 and "nothing to replay" in again.stdout, again.stdout + again.stderr
        assert metric_rows(back.uri, out) == rows
    finally:
        back.stop()


def test_logging_to_a_dead_server_returns_at_once_and_close_writes_the_outbox(tmp_path, capfd) -> None:
    uri = f"http://127.0.0.1:{free_port()}"  # nothing listens there
    box = Outbox(uri, "0123abcd", tmp_path / OUTBOX_DIRNAME, flush_timeout_s=0.5).start()
    start = time.perf_counter()
    for step in range(100):
        box.log(metrics={"loss": 1.0 / (step + 1)}, step=step)
    box.log(params={"lr": "0.001"}, tags={"preset": "full"})
    box.terminate("FINISHED")
    assert time.perf_counter() - start < 0.5  # no network on the caller's thread
    path = box.close()
    assert path is not None and path.parent == tmp_path / OUTBOX_DIRNAME
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert len(lines) == 102 and {(r["run_id"], r["tracking_uri"]) for r in lines} == {("0123abcd", uri)}
    assert [r["metrics"][0]["step"] for r in lines[:100]] == list(range(100))
    assert lines[100]["params"] == {"lr": "0.001"} and lines[101]["op"] == "terminate"
    err = capfd.readouterr().err
    assert f"send them with: {REPLAY_COMMAND} {tmp_path / OUTBOX_DIRNAME}" in err and "Traceback" not in err


def test_replay_skips_what_an_earlier_replay_sent_and_what_the_store_refuses(tmp_path, capfd) -> None:
    from mlflow import MlflowClient

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = MlflowClient(uri)
    run_id = client.create_run(client.create_experiment("outbox")).info.run_id
    client.log_param(run_id, "lr", "0.001")
    records = [batch_record({"loss": float(s)}, s, timestamp_ms=1_000 + s) for s in range(4)]
    records.insert(2, batch_record(params={"lr": "0.1"}))  # another value: the store refuses it
    records.append({"op": "terminate", "status": "FINISHED", "end_time": 5_000})
    folder = tmp_path / "run" / OUTBOX_DIRNAME
    spooled = write_spool(folder, uri, run_id, records)
    (folder / f"{spooled.name}.sent").write_text("1\n")  # an earlier replay sent the first record, then stopped

    report = replay(tmp_path / "run")
    assert (report.sent, report.already_sent, report.refused) == (4, 1, 1) and report.runs == {run_id: uri}
    assert [m.step for m in client.get_metric_history(run_id, "loss")] == [1, 2, 3]  # step 0: the earlier replay's
    run = client.get_run(run_id)
    assert run.info.status == "FINISHED" and run.data.params["lr"] == "0.001"
    assert "MLflow refused 0 metrics, 1 params, 0 tags" in capfd.readouterr().err
    assert not list(folder.iterdir())
    assert replay(tmp_path / "run").files == []  # again: nothing left, nothing sent twice
    with pytest.raises(FileNotFoundError, match="no tracking outbox there"):
        replay(tmp_path)
