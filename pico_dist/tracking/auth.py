"""Credentials for an MLflow server that lets in only its users (``mlflow server --app-name basic-auth``).

Every command reads them from the environment, as MLflow's own client does: ``MLFLOW_TRACKING_USERNAME`` and
``MLFLOW_TRACKING_PASSWORD`` (HTTP basic auth; each, when unset, from ``~/.mlflow/credentials``, section
``[mlflow]``, keys ``mlflow_tracking_username`` / ``mlflow_tracking_password``), else ``MLFLOW_TRACKING_TOKEN`` (a
bearer token). MLflow's client sends them itself; the project's own requests to the server
(`pico_dist.tracking.uri.check_tracking_uri`'s health check and `probe_login`) send them through `request_auth`.

What goes wrong, in one line each (`TrackingAuthError`, bad input: exit code 1):

- 401 without credentials: ``MLflow server http://… requires a login: set MLFLOW_TRACKING_USERNAME and
  MLFLOW_TRACKING_PASSWORD`` (or only the one that is missing);
- 401 with credentials: ``MLflow server http://… rejected the credentials of MLFLOW_TRACKING_USERNAME=<user> …``;
- 403 when a run starts (`explain_denied_writes`, around the `Tracker`'s start): ``user <user> may not write to
  experiment <name> on http://… (403): ask its admin for EDIT permission``.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import requests
from requests.auth import AuthBase, HTTPBasicAuth

from pico_dist.errors import TrackingAuthError, TrackingUnavailable

USERNAME_ENV = "MLFLOW_TRACKING_USERNAME"
PASSWORD_ENV = "MLFLOW_TRACKING_PASSWORD"
TOKEN_ENV = "MLFLOW_TRACKING_TOKEN"
#: An endpoint that a basic-auth server answers only after a login, and that any user who may read is answered.
PROBE_PATH = "/api/2.0/mlflow/experiments/search"
PROBE_PARAMS = {"max_results": "1"}


def _host_creds(uri: str = "http://127.0.0.1"):
    """MLflow's client's own reading of the credentials (`mlflow.utils.credentials.get_default_host_creds`: the
    environment, else ``~/.mlflow/credentials``; the TLS variables)."""
    from mlflow.utils.credentials import get_default_host_creds

    return get_default_host_creds(uri)


def tracking_credentials() -> tuple[str, str] | None:
    """(username, password) as MLflow's client reads them; None unless both are there and non-empty (MLflow's
    client, too, sends basic auth only with both)."""
    creds = _host_creds()
    return (creds.username, creds.password) if creds.username and creds.password else None


def missing_credentials() -> list[str]:
    """The credential variables that are unset or empty: both names, one of them, or none."""
    creds = _host_creds()
    return [name for name, value in ((USERNAME_ENV, creds.username), (PASSWORD_ENV, creds.password)) if not value]


class _Bearer(AuthBase):
    def __init__(self, token: str):
        self.token = token

    def __call__(self, r: requests.PreparedRequest) -> requests.PreparedRequest:
        r.headers["Authorization"] = f"Bearer {self.token}"
        return r


def request_auth() -> AuthBase | None:
    """What a `requests` call to the tracking server authenticates with, as MLflow's client would: basic auth from
    `tracking_credentials`, else a bearer ``MLFLOW_TRACKING_TOKEN``, else nothing."""
    credentials = tracking_credentials()
    if credentials is not None:
        return HTTPBasicAuth(*credentials)
    token = _host_creds().token
    return _Bearer(token) if token else None


def tls_verify() -> bool | str:
    """``verify`` of a `requests` call, as MLflow's client sets it: False with ``MLFLOW_TRACKING_INSECURE_TLS=true``,
    the CA bundle of ``MLFLOW_TRACKING_SERVER_CERT_PATH``, else True."""
    creds = _host_creds()
    if creds.ignore_tls_verification:
        return False
    return creds.server_cert_path or True


def login_error(uri: str, status: int = 401) -> TrackingAuthError:
    """The one line for a server that answered ``status`` (401: not logged in) to these credentials."""
    credentials = tracking_credentials()
    if credentials is not None:
        return TrackingAuthError(
            f"MLflow server {uri} rejected the credentials of {USERNAME_ENV}={credentials[0]} ({status}): "
            f"check {USERNAME_ENV} and {PASSWORD_ENV}"
        )
    if _host_creds().token:  # sent instead of an incomplete login, as MLflow's client does
        return TrackingAuthError(f"MLflow server {uri} rejected the token of {TOKEN_ENV} ({status})")
    missing = missing_credentials()
    given = [name for name in (USERNAME_ENV, PASSWORD_ENV) if name not in missing]
    also = f" ({given[0]} is set)" if given else ""
    return TrackingAuthError(f"MLflow server {uri} requires a login: set {' and '.join(missing)}{also}")


def probe_login(uri: str, timeout_s: float = 5.0) -> None:
    """Ask the server at ``uri`` (http(s)) one authenticated question (`PROBE_PATH`) with this environment's
    credentials: a 401 is a `TrackingAuthError` naming the variable to set or fix (a 403 one naming the user who
    may not read); no answer within ``timeout_s`` is `TrackingUnavailable`. A server without authentication answers
    200; other answers are left to MLflow's client, which says more about them."""
    url = uri.rstrip("/") + PROBE_PATH
    try:
        r = requests.get(url, params=PROBE_PARAMS, auth=request_auth(), verify=tls_verify(), timeout=timeout_s)
    except requests.RequestException as e:
        raise TrackingUnavailable(
            f"MLflow tracking server {uri}: {PROBE_PATH} did not answer ({type(e).__name__} within {timeout_s:g} s)"
        ) from e
    if r.status_code == 401:
        raise login_error(uri, r.status_code)
    if r.status_code == 403:
        raise TrackingAuthError(
            f"user {tracking_user()} may not read experiments on {uri} (403): ask its admin for READ permission"
        )


def tracking_user() -> str:
    """Who the server sees, for messages: ``MLFLOW_TRACKING_USERNAME``, the token's holder, or anonymous."""
    credentials = tracking_credentials()
    if credentials is not None:
        return credentials[0]
    return f"(the holder of {TOKEN_ENV})" if _host_creds().token else "(anonymous)"


def http_status(error: BaseException) -> int | None:
    """The HTTP status of an MLflow error (``MlflowException.get_http_status_code``: 401 for UNAUTHENTICATED, 403
    for PERMISSION_DENIED, …); None for anything else."""
    get = getattr(error, "get_http_status_code", None)
    try:
        return int(get()) if callable(get) else None
    except (TypeError, ValueError):
        return None


def denied_write_error(uri: str, experiment: str) -> TrackingAuthError:
    """The one line for a 403 on a write to ``experiment``."""
    return TrackingAuthError(
        f"user {tracking_user()} may not write to experiment {experiment} on {uri} (403): "
        "ask its admin for EDIT permission"
    )


@contextmanager
def explain_denied_writes(uri: str, experiment: str) -> Iterator[None]:
    """Turn MLflow's errors of a login the server refuses into one line: 403 (PERMISSION_DENIED) into
    `denied_write_error`, 401 into `login_error`. Everything else propagates unchanged. Wraps where a `Tracker`
    creates its experiment and starts its run, the first writes a training makes."""
    from mlflow.exceptions import MlflowException

    try:
        yield
    except MlflowException as e:
        status = http_status(e)
        if status == 403:
            raise denied_write_error(uri, experiment) from e
        if status == 401:
            raise login_error(uri) from e
        raise
