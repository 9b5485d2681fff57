"""A local MLflow tracking server (`MlflowServer`, an ``mlflow server`` subprocess) and the free port it listens on
(`free_port`, which the tests' and the sweeps' other servers take theirs from too)."""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TextIO

import requests

from pico_dist.errors import TrackingUnavailable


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
        extra_args: Sequence[str] = (),
        env: Mapping[str, str] | None = None,
    ):
        self.root = Path(root).resolve()
        self.extra_args = list(extra_args)  # e.g. ["--app-name", "basic-auth"]
        self.env = dict(env or {})  # added to this process's environment (e.g. MLFLOW_AUTH_CONFIG_PATH)
        self.backend_store_uri = backend_store_uri or f"sqlite:///{self.root / 'mlflow.db'}"
        self.port = port or free_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        self.startup_timeout_s = startup_timeout_s
        self._proc: subprocess.Popen | None = None
        self._log: TextIO | None = None

    @property
    def pid(self) -> int:
        """The server process's id, once `start` has launched it."""
        if self._proc is None:
            raise RuntimeError(f"{self.uri}: the mlflow server has not been started")
        return self._proc.pid

    def start(self, while_starting: Callable[[], None] | None = None) -> MlflowServer:
        """Launch the server and wait for its health check; ``while_starting`` runs in between (a sweep starts Ray
        there: the server's start-up, its store's migrations included, takes seconds)."""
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
            *self.extra_args,
        ]
        self._log = open(self.root / "mlflow-server.log", "w")  # noqa: SIM115 - closed in stop()
        # MLflow 3's job runner (GenAI scorers: a runner and 5+ Huey consumer processes) is of no use to tracking,
        # and each of its processes imports MLflow at start-up; off unless the caller's environment turns it on.
        env = {"MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false", **os.environ, **self.env}
        self._proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT, cwd=self.root, env=env)
        if while_starting is not None:
            try:
                while_starting()
            except BaseException:
                self.stop()
                raise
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


#: Ports `free_port` handed out in this process: each is free when handed out, but not yet bound by whoever asked.
_HANDED_OUT: set[int] = set()


def free_port() -> int:
    """A free TCP port on 127.0.0.1 that this process has not handed out before. The OS may give the same free port
    twice while its first taker is still starting up (a sweep's MLflow server and its Ray dashboard, asked for one
    after the other, collided so: Ray failed with "already occupied")."""
    while (port := _os_free_port()) in _HANDED_OUT:
        pass
    _HANDED_OUT.add(port)
    return port


def _os_free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
