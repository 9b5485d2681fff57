"""A sweep from start to end: Ray, the MLflow tracking server and parent run, the Tuner, the summary of trials.

Ray: ``address=None`` starts a local Ray (``num_cpus`` of this machine, or fewer); ``"auto"`` (or ``ray://…``, or
``$RAY_ADDRESS``) joins a running cluster, which is what ``ray submit`` and ``ray start --head`` give.

MLflow: trials are separate processes, so they log through a tracking server, never to one sqlite file at once.
When ``$MLFLOW_TRACKING_URI`` (or the given URI) is an http(s) server it is used; otherwise the sweep starts a local
``mlflow server`` on the sqlite file the training would have used (`resolve_tracking_uri`), so the sweep's runs sit
beside the others; a watchdog process stops that server should the driver die without stopping it (SIGKILL, OOM).
One parent run per sweep (its id kept in ``sweep.json`` so ``--resume`` continues it, and found by its ``sweep_id``
tag should the driver have died before writing it); each trial is a child run.

A driver killed mid-sweep (``--resume`` then continues it): trials Tune had not yet saved as finished are run again
and report the metrics they finished with (`pico_dist.sweep.trial.DONE_MARKER`), trials that were running
continue from their last checkpoint and MLflow run, and each trial keeps one child run
(`pico_dist.sweep.trial.supersede_earlier_runs`).

Layout of ``<out_root>/<name>/``: ``sweep.json`` (options, parent run), ``tune/`` (Tune's experiment state,
restorable), ``trials/<trial_id>/`` (each trial's run: checkpoints, eval, history, trial.json), ``trials.json``
(one row per trial: params, status, error, metrics) and the report files.
"""

from __future__ import annotations

import json
import os
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, ExitStack, contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from pico_dist.io import atomic_write
from pico_dist.sweep.preflight import check_trial_data, trial_configs
from pico_dist.sweep.space import describe_space
from pico_dist.sweep.trial import TrialSpec, env_var, run_trial, supersede_run
from pico_dist.tracking.run_names import sweep_run_name
from pico_dist.tracking.server import MlflowServer, free_port
from pico_dist.tracking.ui import browse_lines, ensure_experiment
from pico_dist.tracking.uri import check_tracking_uri, resolve_tracking_uri
from pico_dist.tracking.watchdog import server_watchdog


@dataclass
class SweepOptions:
    """How a sweep runs (the entry scripts' flags). Paths are resolved to absolute ones before Ray starts."""

    name: str
    config: str
    overrides: list[str] = field(default_factory=list)
    data_root: str | None = None
    out_root: str = "runs/sweeps"
    address: str | None = None
    num_cpus: int | None = None
    gpus_per_trial: float = 1.0
    cpus_per_trial: float = 1.0
    max_concurrent: int | None = None
    max_failures: int = 2
    checkpoint_every: int = 1
    resume: bool = False
    retry_errored: bool = False
    tracking_uri: str | None = None
    experiment: str = "pico-sweep"
    storage_path: str | None = None  # Tune's storage: a shared folder or s3:// on a multi-node cluster
    tags: dict[str, str] = field(default_factory=dict)
    stop: dict[str, float] | None = None  # Tune's stop criteria per trial, e.g. {"training_iteration": 3}

    @property
    def sweep_dir(self) -> Path:
        return (Path(self.out_root) / self.name).resolve()


@dataclass
class TrialRow:
    """One trial's outcome: params, Tune status, error (None unless it failed for good), the last reported
    metrics and the trial's folder."""

    trial_id: str
    params: dict[str, Any]
    status: str
    error: str | None
    metrics: dict[str, Any]
    path: str


@dataclass
class SweepResult:
    """The sweep's folder, MLflow parent run and URI (``browse``: how to open the runs afterwards, one per line: the
    parent run's URL and the runs table of the sweep, or the ``mlflow ui`` command first), one row per trial, wall
    time and the Tune ResultGrid."""

    sweep_dir: Path
    parent_run_id: str | None
    tracking_uri: str | None
    rows: list[TrialRow]
    wall_s: float
    browse: str = ""
    results: Any = None


# ---------------------------------------------------------------------------------------------- tracking


@contextmanager
def tracking_server(uri: str | None, while_starting: Callable[[], None] = lambda: None) -> Iterator[tuple[str, str]]:
    """(the http(s) tracking URI trials log to, how to browse the runs afterwards): ``uri`` (or
    $MLFLOW_TRACKING_URI) when it is a server, else a local ``mlflow server`` on that sqlite store (started here,
    stopped on exit; browse it with ``mlflow ui --backend-store-uri <store>``). ``while_starting`` runs while a
    local server starts up (the sweep starts Ray meanwhile)."""
    resolved = resolve_tracking_uri(uri)
    check_tracking_uri(resolved)
    if resolved.startswith(("http://", "https://")):
        while_starting()
        yield resolved, resolved
        return
    if not resolved.startswith("sqlite:///"):
        raise ValueError(f"tracking URI {resolved}: a sweep needs an http(s) server or a sqlite:/// store to serve")
    db = Path(resolved.removeprefix("sqlite:///"))
    server = MlflowServer(db.parent, backend_store_uri=resolved)  # without MLflow 3's job runner (MlflowServer)
    with ExitStack() as watched:

        def starting() -> None:
            # The server's process exists now (MlflowServer.start launched it before calling this).
            watched.enter_context(server_watchdog(server.pid))
            while_starting()

        server.start(starting)
        try:
            yield server.uri, f"mlflow ui --backend-store-uri {resolved}"
        finally:
            server.stop()


def start_parent_run(
    uri: str, experiment: str, name: str, run_id: str | None, tags: dict[str, str], resume: bool = False
) -> str:
    """The sweep's parent MLflow run (a new one, or ``run_id`` continued; with ``resume`` and no ``run_id``, the
    run tagged with this ``sweep_id`` if there is one: the driver died before it wrote ``sweep.json``); returns its
    id. Not left active."""
    from mlflow import MlflowClient

    client = MlflowClient(uri)
    if run_id is None and resume:
        run_id = find_parent_run(uri, experiment, tags["sweep_id"])
    if run_id is not None:
        client.update_run(run_id, status="RUNNING")
        return run_id
    exp_id = ensure_experiment(uri, experiment)
    run = client.create_run(exp_id, run_name=name, tags={"sweep": "true", **tags})
    return run.info.run_id


def find_parent_run(uri: str, experiment: str, sweep_id: str) -> str | None:
    """The first parent run of the sweep ``sweep_id`` in ``experiment`` (None when there is none)."""
    from mlflow import MlflowClient

    client = MlflowClient(uri)
    exp = client.get_experiment_by_name(experiment)
    if exp is None:
        return None
    query = f"tags.sweep = 'true' and tags.sweep_id = '{sweep_id}'"
    runs = client.search_runs([exp.experiment_id], query, order_by=["attributes.start_time ASC"], max_results=1)
    return runs[0].info.run_id if runs else None


# ---------------------------------------------------------------------------------------------- ray and tune


def init_ray(address: str | None, num_cpus: int | None, dashboard: bool = True) -> bool:
    """Join ``address`` (``auto``, ``host:port``, ``ray://…``; or $RAY_ADDRESS) or start a local Ray, with its
    dashboard when ``dashboard`` (Ray Train V2 needs it: its placement-group cleaner frees a stopped trial's workers
    through the dashboard's API); True when this call connected (the sweep then disconnects at its end, which stops a
    local Ray)."""
    import ray

    address = address or os.environ.get("RAY_ADDRESS") or None
    if ray.is_initialized():
        return False
    kw: dict[str, Any] = {"log_to_driver": True}
    if address is None:
        # Always a new Ray, never one that `ray start` left on this machine; its actors (Ray Train's placement-group
        # cleaner among them) find its API server by RAY_API_SERVER_ADDRESS, not by /tmp/ray/ray_current_cluster,
        # which may name another (or a dead) cluster.
        port = free_port()
        env = {"RAY_API_SERVER_ADDRESS": f"http://127.0.0.1:{port}"}
        ray.init(
            address="local",
            num_cpus=num_cpus,
            include_dashboard=dashboard,
            dashboard_port=port,
            runtime_env={"env_vars": env},
            **kw,
        )
    else:
        ray.init(address=address, include_dashboard=True, **kw)
    return True


def trial_resources(opts: SweepOptions, workers_per_trial: int) -> dict[str, float]:
    """Resources of one trial's own process: the whole trial (1 worker), or just the driver of a TorchTrainer whose
    workers ask for their own. GPUs as asked on a cluster joined by address (its GPU nodes may start later), else
    only when the Ray this sweep runs on has a GPU (Ray's own count, not torch's: the driver loads no torch)."""
    import ray

    if workers_per_trial > 1:
        return {"cpu": 0.5}
    has_gpu = bool(opts.address) or ray.cluster_resources().get("GPU", 0.0) > 0
    return {"cpu": opts.cpus_per_trial, "gpu": opts.gpus_per_trial if has_gpu else 0.0}


def _shutdown_ray() -> None:
    import ray

    ray.shutdown()


def build_tuner(
    opts: SweepOptions,
    spec: TrialSpec,
    param_space: dict[str, Any],
    tune_config_kw: dict[str, Any],
    workers_per_trial: int,
):
    """A new Tuner, or the interrupted sweep's (``opts.resume``) restored from ``tune/`` with its finished trials."""
    from ray import tune
    from ray.tune.logger import CSVLoggerCallback, JsonLoggerCallback

    trainable = tune.with_resources(
        tune.with_parameters(run_trial, spec=spec), trial_resources(opts, workers_per_trial)
    )
    storage = opts.storage_path or str(opts.sweep_dir / "tune")
    experiment_path = f"{storage.rstrip('/')}/{opts.name}"
    if opts.resume:
        if not tune.Tuner.can_restore(experiment_path):
            raise FileNotFoundError(f"{experiment_path}: no sweep to resume there (run it without --resume first)")
        return tune.Tuner.restore(experiment_path, trainable, resume_unfinished=True, resume_errored=opts.retry_errored)
    return tune.Tuner(
        trainable,
        param_space=param_space,
        # One-process trials reuse their actor (no new Python, torch and CUDA start per trial); the trial resets
        # Accelerate's process-wide state itself.
        tune_config=tune.TuneConfig(
            max_concurrent_trials=opts.max_concurrent, reuse_actors=workers_per_trial == 1, **tune_config_kw
        ),
        run_config=tune.RunConfig(
            name=opts.name,
            storage_path=storage,
            failure_config=tune.FailureConfig(max_failures=opts.max_failures),
            checkpoint_config=tune.CheckpointConfig(num_to_keep=1),
            stop=opts.stop,
            verbose=1,
            callbacks=[CSVLoggerCallback(), JsonLoggerCallback()],  # Tune's result files; see _no_tensorboard_logger
        ),
    )


def _no_tensorboard_logger() -> AbstractContextManager[None]:
    """Tune without its automatic loggers while the sweep runs (the build passes its CSV and JSON ones): the
    TensorBoard logger that Tune adds when tensorboardX is installed (ray[tune] installs it) imports torch into
    the driver, which otherwise needs none, for files nobody reads here (runs are compared in MLflow)."""
    return env_var("TUNE_DISABLE_AUTO_CALLBACK_LOGGERS", "1")


def tune_statuses(results) -> list[str | None]:
    """Tune's own status of each trial of a ResultGrid, in its order (None where this Ray does not expose it).

    A ResultGrid has no public per-trial status, so this reads the trials of its private ``_experiment_analysis``;
    tests/test_sweeps.py checks on a real sweep that this Ray still has them (without them an interrupted trial
    would read STOPPED, not UNFINISHED)."""
    trials = getattr(getattr(results, "_experiment_analysis", None), "trials", None)
    if trials is None or len(trials) != len(results):
        return [None] * len(results)
    return [str(t.status) for t in trials]


def rows_of(results) -> list[TrialRow]:
    """One `TrialRow` per trial of a Tune ResultGrid. ``status``: ERROR; TERMINATED (trained to its end); STOPPED
    (ended early by the scheduler or the in-loop rule); UNFINISHED (pending, running or paused when the sweep was
    stopped: ``--resume`` continues it)."""
    rows = []
    for r, tune_status in zip(results, tune_statuses(results), strict=True):
        metrics = dict(r.metrics or {})
        params = {k: v for k, v in (r.config or {}).items()}
        error = None if r.error is None else f"{type(r.error).__name__}: {str(r.error).strip().splitlines()[-1]}"
        status = "ERROR" if r.error is not None else ("TERMINATED" if "done_epochs" in metrics else "STOPPED")
        if status != "ERROR" and tune_status not in (None, "TERMINATED", "ERROR"):
            status = "UNFINISHED"
        trial_id = str(metrics.get("trial_id") or Path(r.path).name)
        rows.append(TrialRow(trial_id, params, status, error, _plain(metrics), str(r.path)))
    return rows


def _plain(d: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        if isinstance(v, int | float | str | bool) or v is None:
            out[k] = v
    return out


# ---------------------------------------------------------------------------------------------- the sweep


def run_sweep(
    opts: SweepOptions,
    param_space: dict[str, Any],
    tune_config_kw: dict[str, Any] | None = None,
    workers_per_trial: int = 1,
    spec_extra: dict[str, Any] | None = None,
    on_done: Callable[[SweepResult], None] | None = None,
) -> SweepResult:
    """Run (or resume) a sweep of `run_trial` over ``param_space``; returns every trial's outcome.

    ``tune_config_kw`` goes to `TuneConfig` (metric, mode, search_alg, scheduler, num_samples);
    ``on_done`` (the report) runs before the parent run and the tracking server close. Every trial's config and
    data are checked first (`pico_dist.sweep.preflight`), before Ray or MLflow start.
    """
    start = time.perf_counter()
    check_trial_data(trial_configs(opts.config, opts.overrides, opts.data_root, param_space))
    sweep_dir = opts.sweep_dir
    state_file, previous, state = _start_state(opts, sweep_dir)
    sweep_id = state["sweep_id"]
    ray_session = ExitStack()  # disconnects from Ray at the end when this sweep connected (stops a local Ray)

    def start_ray() -> None:
        if init_ray(opts.address, opts.num_cpus, dashboard=workers_per_trial > 1):  # one-process trials need none
            ray_session.callback(_shutdown_ray)

    with ray_session, tracking_server(opts.tracking_uri, start_ray) as (uri, _):
        parent_name, tags = sweep_run_name(opts.name, describe_space(param_space)), {**opts.tags, "sweep_id": sweep_id}
        parent = start_parent_run(
            uri, opts.experiment, parent_name, previous.get("parent_run_id"), tags, resume=opts.resume
        )
        write_state(state_file, {**state, "parent_run_id": parent, "tracking_uri": uri})  # before any trial starts
        browse = "\n".join(sweep_browse_lines(resolve_tracking_uri(opts.tracking_uri), uri, parent, sweep_id))
        spec = _trial_spec(opts, sweep_dir, sweep_id, uri, parent, workers_per_trial, spec_extra)
        status = "FAILED"
        try:
            with _no_tensorboard_logger():
                results = build_tuner(opts, spec, param_space, tune_config_kw or {}, workers_per_trial).fit()
            result = _collect(sweep_dir, results, uri, parent, start, browse)
            if on_done is not None:
                on_done(result)
            status = "FINISHED"
        finally:
            _end_parent(uri, parent, status)
    result.wall_s = time.perf_counter() - start
    return result


def _start_state(opts: SweepOptions, sweep_dir: Path) -> tuple[Path, dict[str, Any], dict[str, Any]]:
    """(``sweep.json``, the state a resumed sweep left in it, the state written now): the sweep's id first (its
    parent run is tagged with it), before a server, Ray or a run starts, so that a driver killed from here on leaves
    a sweep.json that --resume continues."""
    sweep_dir.mkdir(parents=True, exist_ok=True)
    state_file = sweep_dir / "sweep.json"
    previous = json.loads(state_file.read_text()) if opts.resume and state_file.is_file() else {}
    sweep_id = previous.get("sweep_id") or f"{opts.name}-{uuid.uuid4().hex[:8]}"
    state = {**previous, "sweep_id": sweep_id, "options": asdict(opts)}
    write_state(state_file, state)
    return state_file, previous, state


def _trial_spec(
    opts: SweepOptions,
    sweep_dir: Path,
    sweep_id: str,
    uri: str,
    parent: str,
    workers_per_trial: int,
    spec_extra: dict[str, Any] | None,
) -> TrialSpec:
    """What every trial of the sweep is given: the base config and overrides, folders, tracking, resources."""
    return TrialSpec(
        config=str(Path(opts.config).resolve()),
        overrides=tuple(opts.overrides),
        data_root=str(Path(opts.data_root).resolve()) if opts.data_root else None,
        sweep_dir=str(sweep_dir),
        sweep_id=sweep_id,
        tracking_uri=uri,
        experiment=opts.experiment,
        parent_run_id=parent,
        workers_per_trial=workers_per_trial,
        gpus_per_worker=1.0 if opts.gpus_per_trial > 0 and workers_per_trial > 1 else 0.0,
        cpus_per_worker=opts.cpus_per_trial,
        checkpoint_every=opts.checkpoint_every,
        **(spec_extra or {}),
    )


def _collect(sweep_dir: Path, results, uri: str, parent: str, start: float, browse: str) -> SweepResult:
    """The fitted Tuner's outcome (``start``: the sweep's `time.perf_counter`): one row per trial (also written to
    ``trials.json``), the child runs Tune left RUNNING closed."""
    rows = rows_of(results)
    close_unfinished_children(uri, parent)
    result = SweepResult(sweep_dir, parent, uri, rows, time.perf_counter() - start, browse, results)
    (sweep_dir / "trials.json").write_text(json.dumps([asdict(r) for r in rows], indent=1, default=str))
    return result


def write_state(path: Path, state: dict[str, Any]) -> None:
    """Write ``sweep.json`` atomically: a driver killed meanwhile leaves the previous one whole."""
    text = json.dumps(state, indent=1, default=str)
    atomic_write(path, lambda f: f.write(text.encode()))


def sweep_browse_lines(store: str, uri: str, parent_run_id: str, sweep_id: str) -> list[str]:
    """How to open the sweep (`browse_lines`): its parent run and the runs table filtered to its runs, on the
    server ``uri`` — or, when the sweep served a local ``store`` itself, through ``mlflow ui`` on that store."""
    from mlflow import MlflowClient

    experiment_id = MlflowClient(uri).get_run(parent_run_id).info.experiment_id
    served = None if store == uri else str(Path(store.removeprefix("sqlite:///")).parent / "mlartifacts")
    return browse_lines(store, experiment_id, parent_run_id, "sweep", f'tags.sweep_id = "{sweep_id}"', served)


def close_unfinished_children(uri: str, parent_run_id: str) -> list[str]:
    """Mark the child runs still RUNNING as KILLED: trials that Tune stopped early or whose process died before they
    could close their run (tag ``stopped``). A RUNNING run of a trial that has another run which ended is an attempt
    that run replaced but that `supersede_earlier_runs` did not find when the trial started again (a run that
    reached the server later, or whose ``trial_id`` tag was not yet what the search asks for): it goes the way of
    the runs that search finds (`supersede_run`), so that each trial keeps one child run. Returns the ids of the runs
    closed."""
    from mlflow import MlflowClient

    client = MlflowClient(uri)
    experiment_id = client.get_run(parent_run_id).info.experiment_id
    children = client.search_runs([experiment_id], f"tags.mlflow.parentRunId = '{parent_run_id}'", max_results=5000)
    ended = {r.data.tags.get("trial_id") for r in children if r.info.status != "RUNNING"}
    closed = []
    for run in (r for r in children if r.info.status == "RUNNING"):
        if run.data.tags.get("trial_id") in ended - {None}:
            supersede_run(client, run)
        else:
            client.set_tag(run.info.run_id, "stopped", "by the scheduler, or its process ended without closing the run")
            client.set_terminated(run.info.run_id, status="KILLED")
        closed.append(run.info.run_id)
    return closed


def _end_parent(uri: str, run_id: str, status: str) -> None:
    from mlflow import MlflowClient

    MlflowClient(uri).set_terminated(run_id, status=status)
