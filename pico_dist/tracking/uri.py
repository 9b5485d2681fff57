"""Where a run's records go: the tracking URI, and whether its store can take a run before any work starts.

Tracking URI: ``tracking.tracking_uri``, else ``$MLFLOW_TRACKING_URI``, else an absolute
``sqlite:///<cwd>/mlflow.db`` (absolute, because Ray Tune changes directory per trial; MLflow 3.x has no
``file:`` store).
"""

from __future__ import annotations

import os
from pathlib import Path

import requests

from pico_dist.errors import TrackingUnavailable, TrackingUriError
from pico_dist.tracking import auth

#: The schemes of MLflow's SQL stores (a driver may follow, ``postgresql+psycopg2://``) and their default ports.
DATABASE_PORTS = {"postgresql": 5432, "mysql": 3306, "mssql": 1433}
#: What a tracking URI may be, for the messages.
SUPPORTED_URIS = (
    "sqlite:///<absolute path>, http(s)://<host>[:<port>] (an MLflow server), a database "
    "(postgresql://, mysql://, mssql://) or databricks"
)


def resolve_tracking_uri(configured: str | None = None) -> str:
    uri = configured or os.environ.get("MLFLOW_TRACKING_URI")
    if uri:
        return uri
    return f"sqlite:///{(Path.cwd() / 'mlflow.db').resolve()}"


def tracking_uri_source(configured: str | None, option: str) -> str:
    """Where `resolve_tracking_uri` took the URI from, for messages: ``option`` (``--tracking-uri``,
    ``tracking.tracking_uri``) when given, else ``$MLFLOW_TRACKING_URI`` when set, else the default sqlite file."""
    if configured:
        return option
    return "$MLFLOW_TRACKING_URI" if os.environ.get("MLFLOW_TRACKING_URI") else "default: ./mlflow.db"


def _scheme(uri: str) -> str:
    """``postgresql+psycopg2://...`` -> ``postgresql``; ``''`` for a plain path."""
    return uri.split("://", 1)[0].split("+", 1)[0].lower() if "://" in uri else ""


def check_tracking_uri(
    uri: str, timeout_s: float = 5.0, *, source: str | None = None, must_exist: bool = False
) -> None:
    """One clear line unless ``uri`` can take a run. `TrackingUriError` (bad input) for a URI that cannot name a store
    here: another scheme than `SUPPORTED_URIS` (MLflow 3's file store included), a relative sqlite path.
    `TrackingUnavailable` for a store that cannot be used: a server must answer its health check within
    ``timeout_s`` (MLflow itself retries for minutes), a database host must accept a connection within
    ``timeout_s``, a sqlite folder must be writable (``must_exist``: the file must exist, for a command that reads
    runs). A server must also let this environment's user in (`pico_dist.tracking.auth.probe_login`: a server
    started with ``--app-name basic-auth`` answers 401 without ``MLFLOW_TRACKING_USERNAME`` /
    ``MLFLOW_TRACKING_PASSWORD`` or with wrong ones: `TrackingAuthError`, a `TrackingUriError`). ``source`` says
    where the URI came from (`tracking_uri_source`)."""
    name = f"tracking URI {uri}" + (f" ({source})" if source else "")
    scheme = _scheme(uri)
    if scheme in ("http", "https"):
        health = uri.rstrip("/") + "/health"
        try:
            r = requests.get(health, auth=auth.request_auth(), verify=auth.tls_verify(), timeout=timeout_s)
        except requests.RequestException as e:
            raise TrackingUnavailable(
                f"MLflow tracking server {uri} cannot be reached ({type(e).__name__} within {timeout_s:g} s"
                f"{f'; from {source}' if source else ''}); start it (e.g. `mlflow server --backend-store-uri "
                "sqlite:///$PWD/mlflow.db`), fix MLFLOW_TRACKING_URI or set tracking.enabled=false"
            ) from e
        if r.status_code == 401:  # a proxy in front of the server that guards every path
            raise auth.login_error(uri)
        if r.status_code != 200:
            raise TrackingUnavailable(f"MLflow tracking server {uri}: {health} answered HTTP {r.status_code}")
        auth.probe_login(uri, timeout_s)  # the health check needs no login; the runs do
    elif scheme == "sqlite":
        if not uri.startswith("sqlite:///"):
            raise TrackingUriError(f"{name}: a sqlite URI is sqlite:///<absolute path> (three slashes)")
        db = Path(uri.removeprefix("sqlite:///"))
        if not db.is_absolute():
            raise TrackingUriError(f"{name}: use an absolute sqlite path (Tune changes directory)")
        if must_exist and not db.is_file():
            raise TrackingUnavailable(
                f"{name}: no MLflow store there ({db} does not exist); pass the store the runs were logged to "
                "(--tracking-uri or MLFLOW_TRACKING_URI)"
            )
        if not os.access(db.parent if db.parent.exists() else Path.cwd(), os.W_OK):
            raise TrackingUnavailable(f"{name}: {db.parent} is not writable")
    elif scheme in DATABASE_PORTS:
        _check_database_host(uri, name, DATABASE_PORTS[scheme], timeout_s)
    elif scheme in ("databricks", "databricks-uc", "uc"):
        return  # credentials and workspace come from the Databricks configuration, not from here
    elif scheme in ("", "file"):
        raise TrackingUriError(f"{name}: MLflow 3.x's file store is not supported; use {SUPPORTED_URIS}")
    else:
        raise TrackingUriError(f"{name}: unsupported scheme {scheme!r}; use {SUPPORTED_URIS}")


def _check_database_host(uri: str, name: str, default_port: int, timeout_s: float) -> None:
    """A database URI's host must accept a TCP connection within ``timeout_s`` (no host: a local socket, unchecked)."""
    import socket
    from urllib.parse import urlsplit

    try:
        parts = urlsplit(uri)
        host, port = parts.hostname, parts.port or default_port
    except ValueError as e:
        raise TrackingUriError(f"{name}: not a valid database URI ({e})") from e
    if not host:
        return
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except OSError as e:
        raise TrackingUnavailable(
            f"{name}: the database at {host}:{port} cannot be reached ({type(e).__name__}, {timeout_s:g} s)"
        ) from e


def is_server(uri: str | None) -> bool:
    return uri is not None and uri.startswith(("http://", "https://"))
