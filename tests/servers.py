"""Servers the tests start for real on 127.0.0.1: PostgreSQL (initdb into a temporary folder, its own port) and the
MLflow tracking server on it or on sqlite. Fixtures wrapping them live in conftest.py.

PostgreSQL refuses to run as root: as root, its commands run as the image's ``postgres`` system user
(``runuser -u postgres --``) on a data folder that user owns.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from pico_dist.tracking.server import MlflowServer, free_port

#: Why the PostgreSQL-backed tests skip on a machine without its server binaries (one line, said once per test).
NO_POSTGRES = "PostgreSQL's initdb is not on PATH: the tests on a PostgreSQL-backed MLflow store are skipped"


def postgres_available() -> bool:
    return shutil.which("initdb") is not None and shutil.which("pg_ctl") is not None


def _as_postgres(cmd: list[str]) -> list[str]:
    """``cmd`` as the ``postgres`` system user when this process is root (PostgreSQL refuses root), else as is."""
    return ["runuser", "-u", "postgres", "--", *cmd] if os.geteuid() == 0 else cmd


class PostgresServer:
    """A throwaway PostgreSQL cluster: ``initdb`` into a fresh folder under the system temp dir (owned by the
    ``postgres`` user when run as root), started on its own port with trust authentication on 127.0.0.1 only.
    ``database(name)`` creates an empty database and returns its SQLAlchemy URI, so that each test gets a store of
    its own from one server. ``with PostgresServer() as pg: pg.database("mlflow")``."""

    def __init__(self, port: int | None = None):
        self.port = port or free_port()
        self.root = Path(tempfile.mkdtemp(prefix="pico-pg-"))
        self.data = self.root / "data"
        self.log = self.root / "postgres.log"
        self._count = 0

    def _run(self, *cmd: str) -> None:
        proc = subprocess.run(_as_postgres(list(cmd)), capture_output=True, text=True, timeout=120)
        if proc.returncode != 0:
            log = self.log.read_text()[-1500:] if self.log.is_file() else ""
            raise RuntimeError(f"{' '.join(cmd)} exited {proc.returncode}: {proc.stderr[-1500:]} {log}")

    def start(self) -> PostgresServer:
        if os.geteuid() == 0:
            shutil.chown(self.root, "postgres", "postgres")
        self._run("initdb", "-D", str(self.data), "-A", "trust", "-U", "postgres", "-E", "UTF8", "--no-sync")
        options = f"-p {self.port} -k {self.root} -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=200"
        self._run("pg_ctl", "-D", str(self.data), "-l", str(self.log), "-o", options, "-w", "-t", "60", "start")
        return self

    def uri(self, database: str) -> str:
        return f"postgresql+psycopg2://postgres@127.0.0.1:{self.port}/{database}"

    def database(self, name: str | None = None) -> str:
        """A new empty database (``name``, or ``mlflow_<n>``); returns its URI."""
        import psycopg2

        self._count += 1
        name = name or f"mlflow_{self._count}"
        conn = psycopg2.connect(host="127.0.0.1", port=self.port, user="postgres", dbname="postgres")
        try:
            conn.autocommit = True
            with conn.cursor() as cur:
                cur.execute(f'CREATE DATABASE "{name}"')
        finally:
            conn.close()
        return self.uri(name)

    def stop(self) -> None:
        if (self.data / "postmaster.pid").is_file():
            self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "-w", "stop")
        shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self) -> PostgresServer:
        try:
            return self.start()
        except BaseException:
            self.stop()
            raise

    def __exit__(self, *exc: object) -> None:
        self.stop()


def mlflow_server(root: Path, store: str, postgres: PostgresServer | None, **kwargs) -> MlflowServer:
    """An (unstarted) `MlflowServer` in ``root`` on ``store``: ``"sqlite"`` (``root/mlflow.db``) or ``"postgresql"``
    (a new database of ``postgres``)."""
    if store == "postgresql":
        if postgres is None:
            raise ValueError("a PostgreSQL-backed MLflow server needs a PostgresServer")
        return MlflowServer(root, backend_store_uri=postgres.database(), **kwargs)
    return MlflowServer(root, **kwargs)
