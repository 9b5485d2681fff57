"""A tracking server that lets in only its users, for real: `mlflow server --app-name basic-auth` on 127.0.0.1
(`MlflowServer`), its auth config an ini written here (admin user and password chosen by the test, users and
permissions in a sqlite file), started once for the module. Nothing is mocked: anonymous and wrong logins get 401,
a READ-only user reads but gets 403 on writes, the project's own commands train with an EDIT user's credentials from
MLFLOW_TRACKING_USERNAME / MLFLOW_TRACKING_PASSWORD, and each kind of refused login is one ``error:`` line naming
the variable to set or the permission to ask for."""

from __future__ import annotations

import os
import secrets
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import pytest
import requests
from helpers import error_line, one_worker, smoke_command
from servers import mlflow_server

from pico_dist.errors import TrackingAuthError, TrackingUriError
from pico_dist.tracking.auth import (
    PASSWORD_ENV,
    PROBE_PARAMS,
    PROBE_PATH,
    TOKEN_ENV,
    USERNAME_ENV,
    tracking_credentials,
)
from pico_dist.tracking.ui import EXPERIMENT_KIND_TAG, ML_EXPERIMENT_KIND
from pico_dist.tracking.uri import check_tracking_uri

pytestmark = one_worker(__name__)  # its module-scoped fixture is built once

ADMIN = ("pico-admin", "admin-" + secrets.token_hex(8))
TRAINER = ("trainer", "trainer-" + secrets.token_hex(8))  # EDIT on the experiment
READER = ("reader", "reader-" + secrets.token_hex(8))  # READ only
EXPERIMENT = "pico-smoke"  # configs/smoke.yaml's tracking.experiment
MODEL = "pico-LND"  # the registered model `pico-dist export` registers into


@contextmanager
def logged_in(user: str | None = None, password: str | None = None) -> Iterator[None]:
    """This process's MLflow credentials are ``user`` / ``password`` (none: anonymous) inside the block."""
    with pytest.MonkeyPatch.context() as mp:
        for name in (USERNAME_ENV, PASSWORD_ENV, TOKEN_ENV):
            mp.delenv(name, raising=False)
        if user is not None:
            mp.setenv(USERNAME_ENV, user)
        if password is not None:
            mp.setenv(PASSWORD_ENV, password)
        yield


def command_env(uri: str, user: str | None = None, password: str | None = None) -> dict[str, str]:
    """A command's environment: this one without MLflow credentials, plus the server and the ones given."""
    env = {k: v for k, v in os.environ.items() if k not in (USERNAME_ENV, PASSWORD_ENV, TOKEN_ENV)}
    env.update({"MLFLOW_TRACKING_URI": uri, "OMP_NUM_THREADS": "1"})
    env.update({k: v for k, v in ((USERNAME_ENV, user), (PASSWORD_ENV, password)) if v is not None})
    return env


@dataclass
class AuthServer:
    uri: str
    experiment_id: str
    run_id: str  # the admin's run in the experiment, with a metric


@pytest.fixture(scope="module")
def auth_server(tmp_path_factory) -> Iterator[AuthServer]:
    """The basic-auth server, its users (an admin, a trainer with EDIT and a reader with READ on the experiment
    `EXPERIMENT`), that experiment with one run of the admin's, and the registered model `MODEL`."""
    from mlflow import MlflowClient
    from mlflow.server import get_app_client

    root = tmp_path_factory.mktemp("auth-server")
    ini = root / "basic_auth.ini"
    ini.write_text(
        "[mlflow]\n"
        "default_permission = READ\n"
        f"database_uri = sqlite:///{root / 'basic_auth.db'}\n"
        f"admin_username = {ADMIN[0]}\n"
        f"admin_password = {ADMIN[1]}\n"
        "authorization_function = mlflow.server.auth:authenticate_request_basic_auth\n"
        "auth_cache_ttl_seconds = 60\n"  # as docker/mlflow-entrypoint.sh: one password hash per login, not request
    )
    env = {"MLFLOW_AUTH_CONFIG_PATH": str(ini), "MLFLOW_FLASK_SERVER_SECRET_KEY": secrets.token_hex(16)}
    unstarted = mlflow_server(root / "mlflow", "sqlite", None, extra_args=["--app-name", "basic-auth"], env=env)
    with unstarted as server, logged_in(*ADMIN):
        users = get_app_client("basic-auth", tracking_uri=server.uri)
        for name, password in (TRAINER, READER):
            users.create_user(name, password)
        client = MlflowClient(server.uri, registry_uri=server.uri)
        experiment_id = client.create_experiment(EXPERIMENT, tags={EXPERIMENT_KIND_TAG: ML_EXPERIMENT_KIND})
        run = client.create_run(experiment_id, run_name="admin-run")
        client.log_metric(run.info.run_id, "val/loss", 1.0, step=0)
        client.create_registered_model(MODEL)
        users.grant_user_permission(TRAINER[0], "experiment", experiment_id, "EDIT")
        users.grant_user_permission(READER[0], "experiment", experiment_id, "READ")
        yield AuthServer(server.uri, experiment_id, run.info.run_id)


CREDENTIALS_FILE = "[mlflow]\nmlflow_tracking_username = file-user\nmlflow_tracking_password = file-password\n"


@pytest.mark.parametrize(
    ("env", "file"),
    [
        ({}, None),
        ({USERNAME_ENV: "u"}, None),
        ({USERNAME_ENV: "u", PASSWORD_ENV: "p"}, None),
        ({TOKEN_ENV: "t"}, None),
        ({PASSWORD_ENV: "p", TOKEN_ENV: "t"}, None),
        ({}, CREDENTIALS_FILE),
        ({USERNAME_ENV: "u"}, CREDENTIALS_FILE),
    ],
    ids=["none", "user only", "user and password", "token", "password and token", "file", "user and file"],
)
def test_credentials_are_read_as_mlflows_client_reads_them(env: dict, file: str | None, tmp_path, monkeypatch) -> None:
    """What the project's own requests send is what MLflow's client sends (`http_request`: basic auth with both
    the username and the password, each from the environment or else ``~/.mlflow/credentials``; else the bearer
    token; else nothing)."""
    from mlflow.utils.credentials import get_default_host_creds
    from requests.auth import HTTPBasicAuth

    from pico_dist.tracking.auth import request_auth

    monkeypatch.setenv("HOME", str(tmp_path))
    if file is not None:
        (tmp_path / ".mlflow").mkdir()
        (tmp_path / ".mlflow" / "credentials").write_text(file)
    for name in (USERNAME_ENV, PASSWORD_ENV, TOKEN_ENV):
        monkeypatch.delenv(name, raising=False)
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    creds = get_default_host_creds("http://127.0.0.1:5000")
    mlflow_sends = (
        ("basic", creds.username, creds.password)
        if creds.username and creds.password
        else ("bearer", creds.token)
        if creds.token
        else None
    )
    ours = request_auth()
    if isinstance(ours, HTTPBasicAuth):
        assert ("basic", ours.username, ours.password) == mlflow_sends
        assert tracking_credentials() == (ours.username, ours.password)
    elif ours is not None:
        assert ("bearer", ours.token) == mlflow_sends and tracking_credentials() is None
    else:
        assert mlflow_sends is None and tracking_credentials() is None


def test_anonymous_and_wrong_logins_get_401(auth_server) -> None:
    def status(auth: tuple[str, str] | None = None, path: str = PROBE_PATH) -> requests.Response:
        return requests.get(auth_server.uri + path, params=PROBE_PARAMS, auth=auth, timeout=30)

    assert status(path="/health").status_code == 200  # the probes of compose and k8s need no login
    anonymous = status()
    assert anonymous.status_code == 401 and anonymous.headers["WWW-Authenticate"].startswith("Basic")
    assert status((ADMIN[0], "not-" + ADMIN[1])).status_code == 401
    assert status((READER[0], TRAINER[1])).status_code == 401  # another user's password
    assert status(READER).status_code == 200


def test_a_read_only_user_reads_but_may_not_log_or_register(auth_server) -> None:
    from mlflow import MlflowClient
    from mlflow.exceptions import MlflowException

    with logged_in(*READER):
        client = MlflowClient(auth_server.uri, registry_uri=auth_server.uri)
        (seen,) = client.search_runs([auth_server.experiment_id], filter_string="attributes.run_name = 'admin-run'")
        assert seen.info.run_id == auth_server.run_id and seen.data.metrics["val/loss"] == 1.0
        with pytest.raises(MlflowException) as logged:
            client.log_metric(auth_server.run_id, "val/loss", 0.5, step=1)
        assert logged.value.get_http_status_code() == 403 and logged.value.error_code == "PERMISSION_DENIED"
        with pytest.raises(MlflowException) as registered:
            client.create_model_version(MODEL, f"runs:/{auth_server.run_id}/model", run_id=auth_server.run_id)
        assert registered.value.get_http_status_code() == 403
    with logged_in(*ADMIN):
        client = MlflowClient(auth_server.uri, registry_uri=auth_server.uri)
        assert [m.value for m in client.get_metric_history(auth_server.run_id, "val/loss")] == [1.0]  # unchanged
        assert not client.search_model_versions(f"name = '{MODEL}'")


def test_check_tracking_uri_names_the_variable_to_set_or_fix(auth_server) -> None:
    uri = auth_server.uri
    with logged_in():
        assert tracking_credentials() is None
        with pytest.raises(TrackingAuthError) as e:
            check_tracking_uri(uri)
        assert str(e.value) == (
            f"MLflow server {uri} requires a login: set MLFLOW_TRACKING_USERNAME and MLFLOW_TRACKING_PASSWORD"
        )
        assert isinstance(e.value, TrackingUriError)  # bad input: exit code 1
    with logged_in(TRAINER[0]), pytest.raises(TrackingAuthError) as e:
        check_tracking_uri(uri)
    assert str(e.value) == (
        f"MLflow server {uri} requires a login: set MLFLOW_TRACKING_PASSWORD (MLFLOW_TRACKING_USERNAME is set)"
    )
    with logged_in(TRAINER[0], "wrong-" + TRAINER[1]), pytest.raises(TrackingAuthError) as e:
        check_tracking_uri(uri)
    assert str(e.value).startswith(f"MLflow server {uri} rejected the credentials of MLFLOW_TRACKING_USERNAME=trainer")
    assert TRAINER[1] not in str(e.value)  # never the password
    with logged_in(*READER):  # a user who may read passes the check (writing is the Tracker's to refuse)
        assert tracking_credentials() == READER
        check_tracking_uri(uri)


@pytest.mark.slow
def test_training_logs_its_run_with_an_edit_users_credentials(auth_server, synth_root, tmp_path) -> None:
    from mlflow import MlflowClient

    out = tmp_path / "run"
    cmd = smoke_command(synth_root, out, "tracking.enabled=true", "tracking.run_name=auth-smoke")
    env = command_env(auth_server.uri, *TRAINER)
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    with logged_in(*ADMIN):
        client = MlflowClient(auth_server.uri)
        filter_string = "attributes.run_name = 'auth-smoke'"
        (arrived,) = client.search_runs([auth_server.experiment_id], filter_string=filter_string)
        assert arrived.info.status == "FINISHED"
        assert [m.step for m in client.get_metric_history(arrived.info.run_id, "val/loss")] == [0, 1]
        assert "config.yaml" in {f.path for f in client.list_artifacts(arrived.info.run_id)}  # uploaded, logged in


@pytest.mark.slow
def test_a_refused_login_is_one_error_line_naming_what_to_fix(auth_server, synth_root, tmp_path) -> None:
    """Three commands at once: training without credentials, an export with a wrong password, and training as the
    READ-only user (the server answers its first write, the run's start, with 403)."""
    from mlflow import MlflowClient

    uri = auth_server.uri
    cases = {
        "no login": (
            smoke_command(synth_root, tmp_path / "anonymous", "tracking.enabled=true"),
            command_env(uri),
            f"error: MLflow server {uri} requires a login: set MLFLOW_TRACKING_USERNAME and MLFLOW_TRACKING_PASSWORD",
        ),
        "wrong password": (
            [sys.executable, "-m", "pico_dist", "export", "--experiment", EXPERIMENT, "--out", str(tmp_path / "x")],
            command_env(uri, TRAINER[0], "wrong-" + TRAINER[1]),
            f"error: MLflow server {uri} rejected the credentials of MLFLOW_TRACKING_USERNAME=trainer (401)",
        ),
        "read only": (
            smoke_command(synth_root, tmp_path / "reader", "tracking.enabled=true"),
            command_env(uri, *READER),
            f"error: user reader may not write to experiment {EXPERIMENT} on {uri} (403): "
            "ask its admin for EDIT permission",
        ),
    }
    with logged_in(*ADMIN):
        admin = MlflowClient(uri)
        before = {r.info.run_id for r in admin.search_runs([auth_server.experiment_id])}
    procs = {
        name: subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for name, (cmd, env, _) in cases.items()
    }
    for name, proc in procs.items():
        _, stderr = proc.communicate(timeout=600)
        assert proc.returncode == 1, f"{name}: rc {proc.returncode}\n{stderr[-3000:]}"
        line = error_line(stderr)
        assert line.startswith(cases[name][2]), f"{name}: {line}"
        assert TRAINER[1] not in stderr and READER[1] not in stderr, f"{name}: a password was printed"
    assert not (tmp_path / "anonymous" / "checkpoints").exists() and not (tmp_path / "reader" / "checkpoints").exists()
    with logged_in(*ADMIN):  # nothing was logged for the refused users
        assert {r.info.run_id for r in admin.search_runs([auth_server.experiment_id])} == before
