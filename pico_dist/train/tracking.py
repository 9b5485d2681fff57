"""MLflow tracking: where runs go, a reachability check before training, and what a run logs.

Tracking URI: ``tracking.tracking_uri``, else ``$MLFLOW_TRACKING_URI``, else an absolute
``sqlite:///<cwd>/mlflow.db`` (absolute, because Ray Tune changes directory per trial; MLflow 3.x has no
``file:`` store). Only the main process logs.
"""

from __future__ import annotations

import os
import platform
import subprocess
import time
from pathlib import Path
from typing import Any

import requests


class TrackingUnavailable(RuntimeError):
    """The tracking server cannot be reached (raised before training starts)."""


def resolve_tracking_uri(configured: str | None = None) -> str:
    uri = configured or os.environ.get("MLFLOW_TRACKING_URI")
    if uri:
        return uri
    return f"sqlite:///{(Path.cwd() / 'mlflow.db').resolve()}"


def check_tracking_uri(uri: str, timeout_s: float = 5.0) -> None:
    """Raise TrackingUnavailable with a clear message unless ``uri`` can take a run."""
    if uri.startswith(("http://", "https://")):
        health = uri.rstrip("/") + "/health"
        try:
            r = requests.get(health, timeout=timeout_s)
        except requests.RequestException as e:
            raise TrackingUnavailable(
                f"MLflow tracking server {uri} cannot be reached ({type(e).__name__}); start it (e.g. `mlflow server "
                f"--backend-store-uri sqlite:///$PWD/mlflow.db`), fix MLFLOW_TRACKING_URI or set tracking.enabled=false"
            ) from e
        if r.status_code != 200:
            raise TrackingUnavailable(f"MLflow tracking server {uri}: {health} answered HTTP {r.status_code}")
    elif uri.startswith("sqlite:///"):
        db = Path(uri.removeprefix("sqlite:///"))
        if not db.is_absolute():
            raise TrackingUnavailable(f"tracking URI {uri}: use an absolute sqlite path (Tune changes directory)")
        if not os.access(db.parent if db.parent.exists() else Path.cwd(), os.W_OK):
            raise TrackingUnavailable(f"tracking URI {uri}: {db.parent} is not writable")
    elif uri.startswith("file:") or "://" not in uri:
        raise TrackingUnavailable(
            f"tracking URI {uri}: MLflow 3.x's file store is not supported; use sqlite:/// or http://"
        )


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=False)
        return out.stdout.strip() or "unknown"
    except OSError:
        return "unknown"


def system_facts(world_size: int, device: str, mixed_precision: str, distributed_type: str) -> dict[str, Any]:
    import accelerate
    import torch
    import torchvision

    return {
        "world_size": world_size,
        "device": device,
        "distributed_type": distributed_type,
        "mixed_precision": mixed_precision,
        "torch_version": torch.__version__,
        "torchvision_version": torchvision.__version__,
        "accelerate_version": accelerate.__version__,
        "python_version": platform.python_version(),
        "hostname": platform.node(),
        "git_commit": git_commit(),
    }


class Tracker:
    """A thin MLflow run: params, per-step metrics, tags, artifacts. ``enabled=False`` makes every call a no-op.
    ``run_id`` continues an existing run (a resumed training); ``parent_run_id`` nests a new run under a parent
    (a sweep's trial under the sweep's run)."""

    def __init__(
        self,
        enabled: bool,
        uri: str | None = None,
        experiment: str = "pico",
        run_name: str | None = None,
        run_id: str | None = None,
        parent_run_id: str | None = None,
    ):
        self.enabled = enabled
        self.run_id: str | None = None
        self.uri = resolve_tracking_uri(uri) if enabled else None
        if not enabled:
            return
        check_tracking_uri(self.uri)
        import mlflow

        self._mlflow = mlflow
        mlflow.set_tracking_uri(self.uri)
        mlflow.set_experiment(experiment)
        if run_id is not None:  # continue a resumed run
            self.run_id = mlflow.start_run(run_id=run_id).info.run_id
        else:
            self.run_id = mlflow.start_run(run_name=run_name, parent_run_id=parent_run_id).info.run_id

    def log_params(self, params: dict[str, Any]) -> None:
        if self.enabled:
            self._mlflow.log_params({k: ("None" if v is None else str(v)[:500]) for k, v in params.items()})

    def set_tags(self, tags: dict[str, Any]) -> None:
        if self.enabled:
            self._mlflow.set_tags({k: str(v) for k, v in tags.items()})

    def log_metrics(self, metrics: dict[str, float], step: int) -> None:
        if self.enabled:
            clean = {k.replace("@", "_"): float(v) for k, v in metrics.items() if v == v}  # drop NaN
            self._mlflow.log_metrics(clean, step=step)

    def log_artifact(self, path: str | Path, artifact_path: str | None = None) -> None:
        if self.enabled and Path(path).exists():
            self._mlflow.log_artifact(str(path), artifact_path=artifact_path)

    def fail(self, error: BaseException) -> None:
        """End the run as FAILED with an ``error`` tag saying what went wrong (one line)."""
        if self.enabled and self.run_id is not None:
            text = " ".join(str(error).split()) or type(error).__name__
            self.set_tags({"error": f"{type(error).__name__}: {text}"[:4000]})
            self.end("FAILED")

    def end(self, status: str = "FINISHED") -> None:
        if self.enabled and self.run_id is not None:
            self._mlflow.end_run(status=status)
            self.run_id = None


class MlflowServer:
    """A local ``mlflow server`` (subprocess) on 127.0.0.1: what a sweep starts when MLFLOW_TRACKING_URI is not a
    server, so that trials in separate processes log through HTTP instead of writing one sqlite file concurrently.

    ``root`` holds the server's log and artifacts (``root/mlartifacts``); the backend store is
    ``backend_store_uri`` (default ``sqlite:///root/mlflow.db``). ``with MlflowServer(root) as server:
    server.uri`` — the server stops on exit (or ``stop()``).
    """

    def __init__(
        self,
        root: str | Path,
        port: int | None = None,
        backend_store_uri: str | None = None,
        startup_timeout_s: float = 120.0,
    ):
        self.root = Path(root).resolve()
        self.backend_store_uri = backend_store_uri or f"sqlite:///{self.root / 'mlflow.db'}"
        self.port = port or _free_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        self.startup_timeout_s = startup_timeout_s
        self._proc: subprocess.Popen | None = None
        self._log = None

    def start(self) -> MlflowServer:
        import sys

        self.root.mkdir(parents=True, exist_ok=True)
        mlflow_bin = Path(sys.executable).parent / "mlflow"
        cmd = [
            str(mlflow_bin) if mlflow_bin.exists() else "mlflow",
            "server",
            "--host",
            "127.0.0.1",
            "--port",
            str(self.port),
            "--workers",
            "1",
            "--backend-store-uri",
            self.backend_store_uri,
            "--artifacts-destination",
            str(self.root / "mlartifacts"),
        ]
        self._log = open(self.root / "mlflow-server.log", "w")  # noqa: SIM115 - closed in stop()
        self._proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT, cwd=self.root)
        deadline = time.monotonic() + self.startup_timeout_s
        while time.monotonic() < deadline:
            if self._proc.poll() is not None:
                log = self.root / "mlflow-server.log"
                raise TrackingUnavailable(
                    f"mlflow server exited with code {self._proc.returncode} ({log}): {self.log_tail()}"
                )
            try:
                if requests.get(f"{self.uri}/health", timeout=1).status_code == 200:
                    return self
            except requests.RequestException:
                time.sleep(0.5)
        self.stop()
        raise TrackingUnavailable(f"mlflow server on {self.uri} did not answer within {self.startup_timeout_s:.0f} s")

    def log_tail(self, chars: int = 2000) -> str:
        path = self.root / "mlflow-server.log"
        return path.read_text()[-chars:] if path.is_file() else ""

    def stop(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self._proc.kill()
        if self._log is not None:
            self._log.close()
        self._proc, self._log = None, None

    def __enter__(self) -> MlflowServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
