"""MLflow tracking: where runs go, a reachability check before training, what a run logs, and links to it.

Tracking URI: ``tracking.tracking_uri``, else ``$MLFLOW_TRACKING_URI``, else an absolute
``sqlite:///<cwd>/mlflow.db`` (absolute, because Ray Tune changes directory per trial; MLflow 3.x has no
``file:`` store). Only the main process logs.

The MLflow UI (3.x) opens an experiment on its GenAI overview unless told otherwise: experiments made here carry
the tag ``mlflow.experimentKind=custom_model_development`` ("Machine learning"), and every printed link asks for
``workflowType=machine_learning`` (the 3.18 UI follows the URL's ``workflowType``, else the browser's last choice,
GenAI by default) and points at the runs table or the run itself.
"""

from __future__ import annotations

import importlib.util
import os
import platform
import shlex
import subprocess
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import quote, urlencode

import numpy as np
import requests

from pico_dist.errors import TrackingUnavailable, TrackingUriError
from pico_dist.tracking import auth
from pico_dist.tracking.outbox import OUTBOX_DIRNAME, Outbox

#: The experiment tag that MLflow 3's UI reads as the experiment's kind, and the kind of a training experiment.
EXPERIMENT_KIND_TAG = "mlflow.experimentKind"
ML_EXPERIMENT_KIND = "custom_model_development"
#: The UI query that shows an experiment as a machine-learning one (runs, metrics, charts) instead of GenAI.
ML_WORKFLOW_QUERY = {"workflowType": "machine_learning"}
#: Where ``mlflow ui`` serves by default.
MLFLOW_UI_URL = "http://127.0.0.1:5000"


# How the SQL stores behind a tracking server word a duplicate key: sqlite, PostgreSQL, MySQL.
DUPLICATE_KEY_MARKERS = ("UNIQUE constraint failed", "duplicate key value", "Duplicate entry")


def retry_on_duplicate_key(call: Callable[[], Any], attempts: int = 5, wait_s: float = 0.2) -> Any:
    """``call()``, called again when the tracking server answers that a row it was inserting exists.

    MLflow's store looks a dataset up, then inserts it when absent; two sweep trials logging the same split
    (``LND/TRAIN``, same digest) at the same moment both miss it, and the later insert fails with a duplicate key
    (seen in a smoke sweep: the trial died at start-up). Called again, the store finds the committed row and only
    links it to the run. Other errors, and the last attempt's, propagate."""
    from mlflow.exceptions import MlflowException

    for attempt in range(attempts):
        try:
            return call()
        except MlflowException as e:
            if attempt == attempts - 1 or not any(m in str(e) for m in DUPLICATE_KEY_MARKERS):
                raise
            time.sleep(wait_s * (attempt + 1))
    raise AssertionError("unreachable")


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
    return bool(uri) and uri.startswith(("http://", "https://"))


def ensure_experiment(uri: str, name: str) -> str:
    """The id of experiment ``name`` at ``uri``, created when absent, tagged `ML_EXPERIMENT_KIND` (so that the UI
    opens on its runs table) unless it already has a kind."""
    from mlflow import MlflowClient
    from mlflow.exceptions import MlflowException

    client = MlflowClient(uri)
    exp = client.get_experiment_by_name(name)
    if exp is None:
        try:
            return client.create_experiment(name, tags={EXPERIMENT_KIND_TAG: ML_EXPERIMENT_KIND})
        except MlflowException:  # created meanwhile by another process (a sweep's trials start together)
            exp = client.get_experiment_by_name(name)
            if exp is None:
                raise
    if EXPERIMENT_KIND_TAG not in exp.tags:
        client.set_experiment_tag(exp.experiment_id, EXPERIMENT_KIND_TAG, ML_EXPERIMENT_KIND)
    return exp.experiment_id


def run_url(base: str, experiment_id: str, run_id: str) -> str:
    """The run's page in the MLflow UI served at ``base`` (``http://host:port``)."""
    return f"{base.rstrip('/')}/#/experiments/{experiment_id}/runs/{run_id}?{urlencode(ML_WORKFLOW_QUERY)}"


def runs_table_url(base: str, experiment_id: str, search_filter: str | None = None) -> str:
    """The experiment's runs table in the MLflow UI at ``base``, filtered by ``search_filter`` (MLflow's search
    syntax, e.g. ``tags.sweep_id = "ablation-1a2b3c4d"``) when given."""
    query = {**ML_WORKFLOW_QUERY, **({"searchFilter": search_filter} if search_filter else {})}
    return f"{base.rstrip('/')}/#/experiments/{experiment_id}/runs?{urlencode(query, quote_via=quote)}"


def browse_lines(
    uri: str,
    experiment_id: str,
    run_id: str,
    what: str = "run",
    search_filter: str | None = None,
    artifacts_destination: str | None = None,
) -> list[str]:
    """How to open a run: for a server, the URL of the run and of the experiment's runs table (filtered by
    ``search_filter``); for a local store, first the ``mlflow ui`` command (with ``--artifacts-destination`` when
    the runs' artifacts were served from there, as a sweep's are), then the URLs it will serve (`MLFLOW_UI_URL`)."""
    base = uri if is_server(uri) else MLFLOW_UI_URL
    lines = []
    if not is_server(uri):
        cmd = ["mlflow", "ui", "--backend-store-uri", uri]
        cmd += ["--artifacts-destination", artifacts_destination] if artifacts_destination else []
        lines.append(f"browse with: {shlex.join(cmd)}  (then open)")
    return lines + [
        f"MLflow {what}: {run_url(base, experiment_id, run_id)}",
        f"runs table: {runs_table_url(base, experiment_id, search_filter)}",
    ]


def run_browse_lines(uri: str, run_id: str, what: str = "run") -> list[str]:
    """`browse_lines` of an existing run (its experiment looked up at ``uri``); empty when it cannot be reached."""
    from mlflow import MlflowClient

    if uri.startswith("sqlite:///") and not Path(uri.removeprefix("sqlite:///")).is_file():
        return []  # do not create an empty store just to look
    try:
        check_tracking_uri(uri)
        experiment_id = MlflowClient(uri).get_run(run_id).info.experiment_id
    except Exception:  # noqa: BLE001 - a link is a courtesy: an unreachable store or unknown run prints none
        return []
    return browse_lines(uri, experiment_id, run_id, what)


def system_metrics_choice(
    setting: bool | None, cuda: bool, have_psutil: bool, have_pynvml: bool
) -> tuple[bool | None, str | None]:
    """(``log_system_metrics`` for ``mlflow.start_run``, a warning or None). ``setting`` None (auto): on when
    training on a GPU, else left to MLflow (``$MLFLOW_ENABLE_SYSTEM_METRICS_LOGGING``, off by default). MLflow
    needs psutil (CPU, memory, disk, network) and nvidia-ml-py for the GPU's utilisation and memory."""
    wanted = setting if setting is not None else (True if cuda else None)
    if wanted and not have_psutil:
        return False, "tracking.system_metrics: psutil is not installed, so no system metrics (pip install psutil)"
    if wanted and cuda and not have_pynvml:
        return wanted, "tracking.system_metrics: nvidia-ml-py is not installed, so no GPU metrics"
    return wanted, None


def resolve_system_metrics(setting: bool | None, cuda: bool) -> bool | None:
    """`system_metrics_choice` with what this environment has installed; warns when something is missing."""
    have = {m: importlib.util.find_spec(m) is not None for m in ("psutil", "pynvml")}
    choice, warning = system_metrics_choice(setting, cuda, have["psutil"], have["pynvml"])
    if warning:
        warnings.warn(warning, stacklevel=2)
    return choice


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
    """A thin MLflow run: params, per-step metrics, tags, dataset inputs, images, artifacts. ``enabled=False`` makes
    every call a no-op. ``run_id`` continues an existing run (a resumed training); ``parent_run_id`` nests a new run
    under a parent (a sweep's trial under the sweep's run). ``system_metrics`` is ``log_system_metrics`` of
    ``mlflow.start_run`` (`resolve_system_metrics`), sampled every ``system_metrics_interval_s`` (None: MLflow's
    10 s or ``$MLFLOW_SYSTEM_METRICS_SAMPLING_INTERVAL``). The run is created while its store answers; what is
    logged after goes through an outbox (`pico_dist.tracking.outbox`) that outlives an outage, and ``outbox_dir``
    (default ``./tracking-outbox``) gets what the store has not taken by `end`."""

    def __init__(
        self,
        enabled: bool,
        uri: str | None = None,
        experiment: str = "pico",
        run_name: str | None = None,
        run_id: str | None = None,
        parent_run_id: str | None = None,
        system_metrics: bool | None = None,
        system_metrics_interval_s: float | None = None,
        outbox_dir: str | Path | None = None,
    ):
        self.enabled = enabled
        self.run_id: str | None = None
        self._outbox: Outbox | None = None  # the run's logging queue (`pico_dist.tracking.outbox`)
        self.experiment_id: str | None = None
        self.uri = resolve_tracking_uri(uri) if enabled else None
        if not enabled:
            return
        check_tracking_uri(self.uri)
        import mlflow

        self._mlflow = mlflow
        mlflow.set_tracking_uri(self.uri)
        with auth.explain_denied_writes(self.uri, experiment):  # a 403 (no EDIT permission): one line
            mlflow.set_experiment(experiment_id=ensure_experiment(self.uri, experiment))
            if system_metrics and system_metrics_interval_s is not None:
                mlflow.set_system_metrics_sampling_interval(system_metrics_interval_s)
            if run_id is not None:  # continue a resumed run
                active = mlflow.start_run(run_id=run_id, log_system_metrics=system_metrics)
            else:
                active = mlflow.start_run(
                    run_name=run_name, parent_run_id=parent_run_id, log_system_metrics=system_metrics
                )
        self.run_id, self.experiment_id = active.info.run_id, active.info.experiment_id
        self._outbox = Outbox(self.uri, self.run_id, Path(outbox_dir or Path.cwd() / OUTBOX_DIRNAME)).start()

    # Params, tags, metrics, dataset inputs, images, artifacts and the run's end go through the run's outbox
    # (`pico_dist.tracking.outbox.Outbox`): queued in this process and sent, in order, by its thread, so that a
    # training step never waits on the server and an outage costs no record (`end` writes what could not be sent
    # to ``outbox_dir`` for `pico-dist tracking replay`).

    def log_params(self, params: dict[str, Any]) -> None:
        if self._outbox is not None:
            self._outbox.log(params={k: ("None" if v is None else str(v)[:500]) for k, v in params.items()})

    def set_tags(self, tags: dict[str, Any]) -> None:
        if self._outbox is not None:
            self._outbox.log(tags={k: str(v) for k, v in tags.items()})

    def log_metrics(self, metrics: dict[str, float], step: int) -> None:
        """``metrics`` at ``step``, stamped now (NaN values left out, ``@`` written ``_``)."""
        if self._outbox is not None:
            clean = {k.replace("@", "_"): float(v) for k, v in metrics.items() if v == v}  # drop NaN
            self._outbox.log(metrics=clean, step=step)

    def log_artifact(self, path: str | Path, artifact_path: str | None = None) -> None:
        """The file at ``path``, as it is when sent (the outbox sends it after what was logged before)."""
        if self._outbox is not None and Path(path).exists():
            self._outbox.log_artifact(path, artifact_path)

    def log_dataset(
        self, name: str, digest: str, source: str | Path, context: str, tags: dict[str, Any] | None = None
    ) -> None:
        """A dataset input of the run (the UI's Dataset column): ``name`` (``LND/TRAIN``), ``digest`` (e.g.
        `pico_dist.data.digest.split_digest`), ``source`` (a local path), ``context`` (``training`` /
        ``evaluation``) and extra input tags. A duplicate-key answer (two trials inserting the same split at once:
        `retry_on_duplicate_key`) is sent again by the outbox."""
        if self._outbox is None:
            return
        from mlflow.data.dataset_source_registry import resolve_dataset_source
        from mlflow.data.meta_dataset import MetaDataset
        from mlflow.utils.mlflow_tags import MLFLOW_DATASET_CONTEXT

        with warnings.catch_warnings():  # a local path matches two equivalent registered sources
            warnings.simplefilter("ignore", UserWarning)
            src = resolve_dataset_source(str(Path(source).resolve()))
        entity = MetaDataset(src, name=name, digest=digest)._to_mlflow_entity()  # what mlflow.log_input sends
        fields = ("name", "digest", "source_type", "source", "schema", "profile")
        input_tags = {**{k: str(v) for k, v in (tags or {}).items()}, MLFLOW_DATASET_CONTEXT: context}
        self._outbox.log_dataset({f: getattr(entity, f) for f in fields}, input_tags)

    def log_image(self, image: np.ndarray, key: str, step: int) -> None:
        """An image (H,W,3) uint8 RGB under ``key`` at ``step`` (the run's Images tab, with a step slider)."""
        if self._outbox is not None:
            self._outbox.log_image(image, key, step)

    def browse_lines(self, what: str = "run") -> list[str]:
        """`browse_lines` of this run (call before `end`); empty when tracking is off."""
        if not self.enabled or self.run_id is None:
            return []
        return browse_lines(self.uri, self.experiment_id, self.run_id, what)

    def fail(self, error: BaseException) -> None:
        """End the run as FAILED with an ``error`` tag saying what went wrong (one line)."""
        if self.enabled and self.run_id is not None:
            text = " ".join(str(error).split()) or type(error).__name__
            self.set_tags({"error": f"{type(error).__name__}: {text}"[:4000]})
            self.end("FAILED")

    def end(self, status: str = "FINISHED") -> None:
        """End the run with ``status``, after everything logged before: the outbox sends it last and waits for the
        server up to ``$PICO_TRACKING_FLUSH_TIMEOUT_S`` (30 s), then writes what is left to its folder, with a
        warning line saying how to replay it."""
        if self.enabled and self.run_id is not None:
            _detach_fluent_run(self.run_id)
            if self._outbox is not None:
                self._outbox.terminate(status)
                self._outbox.close()
                self._outbox = None
            self.run_id = None


def _detach_fluent_run(run_id: str) -> None:
    """`mlflow.end_run` without its ``set_terminated`` call (the outbox sends the run's end): ``run_id`` leaves
    MLflow's active-run stack, and its system-metrics monitor stops. Otherwise MLflow's own exit handler would end
    the run FINISHED again, through the network, waiting out its retries when the server is down."""
    from mlflow.environment_variables import MLFLOW_RUN_ID
    from mlflow.tracking import fluent

    stack = fluent._active_run_stack.get()
    if stack and stack[-1].info.run_id == run_id:
        MLFLOW_RUN_ID.unset()
        stack.pop()
        fluent._last_active_run_id.set(run_id)
    monitor = fluent.run_id_to_system_metrics_monitor.pop(run_id, None)
    if monitor is not None:
        monitor.finish()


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
        self._log = None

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
