"""MLflow for real: a `mlflow server` on localhost with a sqlite backend, a smoke run against it, and
everything read back through MlflowClient. Never mocked."""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import pytest
from helpers import free_port, run, smoke_command

from pico_dist.errors import TrackingUriError
from pico_dist.losses import PRESETS
from pico_dist.tracking.uri import check_tracking_uri, resolve_tracking_uri


@pytest.fixture
def mlflow_server(shared_mlflow) -> str:
    """A real MLflow server on PostgreSQL, the store of docker/ and k8s/, shared by the session's tests."""
    return shared_mlflow.uri


def test_default_uri_is_an_absolute_sqlite_file(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.chdir(tmp_path)
    assert resolve_tracking_uri() == f"sqlite:///{tmp_path.resolve() / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "http://example.invalid:5000")
    assert resolve_tracking_uri() == "http://example.invalid:5000"
    assert resolve_tracking_uri("sqlite:////x/y.db") == "sqlite:////x/y.db"
    with pytest.raises(TrackingUriError, match="file store"):  # bad input (exit 1), not an unreachable store
        check_tracking_uri("file:///tmp/mlruns")
    with pytest.raises(TrackingUriError, match="absolute"):
        check_tracking_uri("sqlite:///rel/mlflow.db")
    with pytest.raises(TrackingUriError, match=r"unsupported scheme 'foo'; use sqlite:///<absolute path>, http\(s\)"):
        check_tracking_uri("foo://bar")


def test_unreachable_server_fails_before_training(synth_root, tmp_path) -> None:
    uri = f"http://127.0.0.1:{free_port()}"  # nothing listens there
    out = tmp_path / "run"
    start = time.time()
    proc = subprocess.run(
        smoke_command(synth_root, out, "tracking.enabled=true"),
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env={**os.environ, "MLFLOW_TRACKING_URI": uri},
    )
    assert proc.returncode == 3, proc.stderr[-2000:]
    assert f"MLflow tracking server {uri} cannot be reached" in proc.stderr
    assert not (out / "checkpoints").exists() and time.time() - start < 120


@pytest.mark.slow
def test_smoke_run_is_logged_to_a_real_server(synth_root, tmp_path, mlflow_server, mlflow_experiment) -> None:
    from mlflow.tracking import MlflowClient

    out = tmp_path / "run"
    server = {"MLFLOW_TRACKING_URI": mlflow_server}
    tracking = ("tracking.enabled=true", f"tracking.experiment={mlflow_experiment}")
    run(smoke_command(synth_root, out, *tracking, "tracking.run_name=smoke-test"), tmp_path, env=server)
    client = MlflowClient(tracking_uri=mlflow_server)
    exp = client.get_experiment_by_name(mlflow_experiment)
    (mlrun,) = client.search_runs([exp.experiment_id], filter_string="attributes.run_name = 'smoke-test'")
    assert mlrun.info.status == "FINISHED"
    p = mlrun.data.params
    assert p["train.optimizer.lr"] == "0.001" and p["loss.preset"] == "full" and p["model.encoder"] == "resnet18"
    tags = mlrun.data.tags
    assert tags["preset"] == "full" and tags["tool"] == "LND" and tags["world_size"] == "1"
    assert "torch_version" in tags and "git_commit" in tags
    for term in [*PRESETS["full"], "loss"]:
        for phase in ("train", "val"):
            history = client.get_metric_history(mlrun.info.run_id, f"{phase}/{term}")
            assert [m.step for m in history] == [0, 1], (phase, term)
    for metric in ("val/trans_error_mm", "val/rot_error_deg", "val/add_10", "test/LND/trans_error_mm"):
        assert client.get_metric_history(mlrun.info.run_id, metric), metric

    def listing(path: str | None = None) -> set[str]:
        return {f.path for f in client.list_artifacts(mlrun.info.run_id, path)}

    assert {"config.yaml", "summary.json", "checkpoints", "results", "plots"} <= listing()
    assert "checkpoints/best.pt" in listing("checkpoints")
    results = listing("results")
    assert {"results/results_LND_TEST.md", "results/results_LND_TEST.csv", "results/error_decomposition.png"} <= results
    local = client.download_artifacts(mlrun.info.run_id, "results/results_LND_TEST.md", str(tmp_path))
    assert "baseline: mean training pose" in Path(local).read_text()

    # Resuming for one more epoch continues the same MLflow run.
    resume = (*tracking, "train.output.resume=auto", "train.epochs=3", "eval.at_end=false")
    run(smoke_command(synth_root, out, *resume), tmp_path, env=server)
    assert len(client.search_runs([exp.experiment_id])) == 1
    assert [m.step for m in client.get_metric_history(mlrun.info.run_id, "val/loss")] == [0, 1, 2]
    assert client.get_run(mlrun.info.run_id).data.tags["resumed_at_epoch"] == "2"


def test_free_port_never_hands_out_a_port_twice(monkeypatch) -> None:
    """The OS may offer a free port again while its first taker is still starting (the sweep's MLflow server and
    its Ray dashboard collided so): `free_port` skips the ports it already handed out."""
    from pico_dist.tracking import server

    offered = iter([40001, 40001, 40001, 40002])
    monkeypatch.setattr(server, "_HANDED_OUT", set())
    monkeypatch.setattr(server, "_os_free_port", lambda: next(offered))
    assert [server.free_port(), server.free_port()] == [40001, 40002]
