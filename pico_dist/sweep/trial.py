"""One Ray Tune trial = one run of `pico_dist.train.loop.train`, the function ``train.py`` runs.

The trial's params are dotted config keys (`pico_dist.sweep.space`); they override the sweep's base config. The
run writes to ``<sweep_dir>/trials/<trial_id>/`` (stable across retries) and reports every epoch's metrics to
Tune, with its checkpoint folder (``last.pt``, ``best.pt``) every ``checkpoint_every`` epochs. A retried trial
(its process killed, FailureConfig) resumes from ``last.pt`` — found in its folder, or restored from Tune's
checkpoint on another node — instead of starting at epoch 0. Early stopping happens inside the loop
(``train.early_stopping.patience``, all ranks agree), so the trial ends on its own and frees its resources.

With ``workers_per_trial > 1`` the trial is a Ray Train V2 `TorchTrainer` whose workers each run `train` (Ray
Train sets up torch.distributed; the Accelerator joins it, ``cpu=True`` on CPU-only nodes); rank 0 reports.

The last report of a finished trial carries its test metrics (``test/<SPLIT>/<metric>``, the headline's crop boxes;
``test_mask/<SPLIT>/<metric>``, the mask boxes) and ``done_epochs``.
``trial.json`` in the trial's folder records the attempt's pid, node and host (the tests kill and place trials by
it); ``attempts.jsonl`` one line per event of every attempt (``start``, each ``epoch`` trained, ``done``,
``skipped``), so that a retried or resumed trial shows which epochs it trained and which it continued.

A trial that ran to its end writes ``trial_done.json`` (its final metrics) before it reports them: restarted
after that (its sweep's driver died before Tune saved the trial as finished, and ``--resume`` runs it again), it
reports the same metrics again instead of training and evaluating a second time. Each trial has one MLflow child
run: a resumed attempt continues the run its checkpoint names; an attempt that starts from epoch 0 again deletes
the run of the attempt it replaces (tagged ``superseded``, KILLED), and every run is created with its
``trial_id`` and ``sweep_id`` tags (``$MLFLOW_RUN_CONTEXT``), so that no run of the trial goes untagged.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import time
from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pico_dist.io import atomic_link
from pico_dist.sweep.space import objective_value, overrides_of, trial_label

if TYPE_CHECKING:
    from mlflow import MlflowClient
    from mlflow.entities import Run

#: The keys of an ablation-grid trial, whose run is named by `pico_dist.train.loop.default_run_name`.
ABLATION_KEYS = frozenset({"loss.preset", "data.tool", "train.seed"})


@dataclass(frozen=True)
class TrialSpec:
    """What every trial of a sweep shares: the base config and overrides, data root, where runs go, tracking.

    ``tracking_uri`` must be a server (trials log concurrently); ``parent_run_id`` the sweep's MLflow run.
    """

    config: str
    overrides: tuple[str, ...] = ()
    data_root: str | None = None
    sweep_dir: str = "runs/sweeps/sweep"
    sweep_id: str = "sweep"
    tracking_uri: str | None = None
    experiment: str = "pico-sweep"
    parent_run_id: str | None = None
    workers_per_trial: int = 1
    gpus_per_worker: float = 0.0
    cpus_per_worker: float = 1.0
    checkpoint_every: int = 1
    objective: dict[str, float] | None = None  # reported as ``objective`` every epoch (`space.parse_objective`)
    log_checkpoints: bool = False  # upload each trial's best.pt to MLflow (else its path is a tag)
    extra_tags: dict[str, str] = field(default_factory=dict)


def trial_overrides(spec: TrialSpec, params: dict[str, Any], out_dir: Path, trial_id: str) -> list[str]:
    """The dotted overrides of one trial: the sweep's, the trial's params, where it writes and logs."""
    tracking = ["tracking.enabled=false"]
    if spec.tracking_uri:
        tracking = [
            "tracking.enabled=true",
            f"tracking.tracking_uri={spec.tracking_uri}",
            f"tracking.experiment={spec.experiment}",
            f"tracking.tags.sweep_id={spec.sweep_id}",
            f"tracking.tags.trial_id={trial_id}",
            f"tracking.log_checkpoint={str(spec.log_checkpoints).lower()}",
        ]
        if not ABLATION_KEYS <= set(params):  # a grid trial keeps the default <preset>-<tool>-<encoder>-s<seed>
            tracking.append(f"tracking.run_name={trial_label(params)}")
        if spec.parent_run_id:
            tracking.append(f"tracking.parent_run_id={spec.parent_run_id}")
        tracking += [f"tracking.tags.{k}={v}" for k, v in spec.extra_tags.items()]
    data = [f"data.root={spec.data_root}"] if spec.data_root else []
    return [
        *spec.overrides,
        *data,
        *overrides_of(params),
        f"train.output.dir={out_dir}",
        "train.output.resume=auto",
        *tracking,
    ]


BEST_IS_LAST = "best_is_last"  # marker in a Tune checkpoint sent without best.pt, because best.pt was last.pt


def checkpoint_to_report(ckpt_dir: Path) -> Path:
    """The folder whose copy Tune keeps: ``ckpt_dir`` itself, or, when ``best.pt`` is ``last.pt`` (one file under
    two names, `pico_dist.io.atomic_link`), ``<ckpt_dir>.report/``: hard links to all but ``best.pt`` and a
    `BEST_IS_LAST` marker, so that Tune stores the weights once, not twice (Ray's copy does not keep links)."""
    best, last = ckpt_dir / "best.pt", ckpt_dir / "last.pt"
    if not (best.is_file() and last.is_file() and os.path.samefile(best, last)):
        return ckpt_dir
    staged = ckpt_dir.with_name(ckpt_dir.name + ".report")
    shutil.rmtree(staged, ignore_errors=True)
    shutil.copytree(ckpt_dir, staged, copy_function=os.link, ignore=shutil.ignore_patterns("best.pt", ".*"))
    (staged / BEST_IS_LAST).write_text("best.pt is this checkpoint's last.pt\n")
    return staged


def _restore_tune_checkpoint(ckpt_dir: Path) -> bool:
    """Copy Tune's latest checkpoint of this trial into ``ckpt_dir`` when the folder has no ``last.pt`` (a retry on
    another node); True when one was restored."""
    from ray import tune

    if (ckpt_dir / "last.pt").is_file():
        return False
    checkpoint = tune.get_checkpoint()
    if checkpoint is None:
        return False
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    with checkpoint.as_directory() as src:
        restore_checkpoint_folder(Path(src), ckpt_dir)
    return True


def restore_checkpoint_folder(reported: Path, ckpt_dir: Path) -> None:
    """Undo `checkpoint_to_report`: copy Tune's folder ``reported`` into ``ckpt_dir``, ``best.pt`` named again."""
    shutil.copytree(reported, ckpt_dir, dirs_exist_ok=True)
    marker = ckpt_dir / BEST_IS_LAST
    if marker.is_file():
        atomic_link(ckpt_dir / "last.pt", ckpt_dir / "best.pt")
        marker.unlink()


def _write_trial_json(out_dir: Path, trial_id: str, params: dict[str, Any], restored: bool) -> None:
    import ray

    out_dir.mkdir(parents=True, exist_ok=True)
    info = {
        "trial_id": trial_id,
        "params": params,
        "pid": os.getpid(),
        "node_id": ray.get_runtime_context().get_node_id(),
        "hostname": socket.gethostname(),
        "started": time.time(),
        "resumed_from_checkpoint": (out_dir / "checkpoints" / "last.pt").is_file(),
        "restored_from_tune": restored,
    }
    (out_dir / "trial.json").write_text(json.dumps(info, indent=1, default=str))


def _final_metrics(result) -> dict[str, float]:
    """The test metrics of a finished run and how many epochs it ran: ``test/<SPLIT>/<metric>`` with the headline's
    crop boxes (``result.box_source``), ``test_mask/<SPLIT>/<metric>`` with the ground-truth mask boxes,
    ``baseline/<SPLIT>/<metric>`` of the mean-pose baseline."""
    out: dict[str, float] = {"done_epochs": float(result.epochs_run), "best_epoch": float(result.best_epoch)}
    for key, sides in result.evaluation.items():
        out.update({f"test/{key}/{k}": float(v) for k, v in sides["ours"].items()})
        out.update({f"baseline/{key}/{k}": float(v) for k, v in sides["baseline"].items()})
    for key, sides in result.evaluation_mask.items():
        out.update({f"test_mask/{key}/{k}": float(v) for k, v in sides["ours"].items()})
    best = next((h for h in result.history if h.get("epoch") == result.best_epoch), None)
    if best is not None:
        out.update({f"best/{k}": float(v) for k, v in best.items() if k != "epoch"})
    return out


#: In a trial's folder: its final metrics, written once it ran to its end (a restarted finished trial reports them).
DONE_MARKER = "trial_done.json"
#: In a trial's folder: one JSON line per event of every attempt (`log_attempt_event`).
ATTEMPTS_LOG = "attempts.jsonl"


def log_attempt_event(out_dir: Path, event: str, **fields: Any) -> None:
    """Append ``{"event", "pid", "time", **fields}`` to the trial's `ATTEMPTS_LOG` (one short write, in append
    mode: the lines of attempts that were killed stay whole)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    line = json.dumps({"event": event, "pid": os.getpid(), "time": time.time(), **fields}, default=str) + "\n"
    with open(out_dir / ATTEMPTS_LOG, "a", encoding="utf-8") as f:
        f.write(line)


def read_attempt_events(out_dir: Path) -> list[dict[str, Any]]:
    """The events of `log_attempt_event`, oldest first (none when the trial never started)."""
    path = Path(out_dir) / ATTEMPTS_LOG
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]


def run_trial(params: dict[str, Any], spec: TrialSpec) -> None:
    """The Tune function trainable: one `train` run with ``params`` on top of ``spec`` (or, when the trial already
    ran to its end, its final metrics reported again: `DONE_MARKER`)."""
    from ray import tune

    trial_id = tune.get_context().get_trial_id()
    out_dir = Path(spec.sweep_dir) / "trials" / trial_id
    done = out_dir / DONE_MARKER
    if done.is_file():
        log_attempt_event(out_dir, "skipped", reason=f"{DONE_MARKER}: the trial already ran to its end")
        tune.report(json.loads(done.read_text())["metrics"], checkpoint=None)
        return
    restored = _restore_tune_checkpoint(out_dir / "checkpoints")
    _write_trial_json(out_dir, trial_id, params, restored)
    last = out_dir / "checkpoints" / "last.pt"
    log_attempt_event(out_dir, "start", resumed_from_checkpoint=last.is_file(), restored_from_tune=restored)
    if spec.tracking_uri and spec.parent_run_id:
        supersede_earlier_runs(spec.tracking_uri, spec.parent_run_id, trial_id, last)
    overrides = trial_overrides(spec, params, out_dir, trial_id)
    run_tags = {"trial_id": trial_id, "sweep_id": spec.sweep_id}
    if spec.workers_per_trial > 1:
        _run_distributed(overrides, spec, out_dir, run_tags)
    else:
        _train_and_report(
            spec.config, overrides, spec.checkpoint_every, spec.objective, report=tune.report, run_tags=run_tags
        )


def _checkpoint_run_id(last: Path) -> tuple[bool, str | None]:
    """(whether ``last`` could be read, the MLflow run id it was logging to). Memory-mapped: the weights are not
    read."""
    import torch

    try:
        ckpt = torch.load(last, map_location="cpu", weights_only=True, mmap=True)
    except Exception:  # noqa: BLE001 - a torn or foreign file: `train` reports it in its own words
        return False, None
    return True, ckpt.get("mlflow_run_id") if isinstance(ckpt, dict) else None


#: The ``superseded`` tag's value on a child run that a later attempt of its trial replaced (and deleted).
SUPERSEDED_TAG = "an earlier attempt of this trial; the trial started again"


def supersede_earlier_runs(uri: str, parent_run_id: str, trial_id: str, last: Path) -> list[str]:
    """Delete the child runs of this trial that the attempt starting now replaces: every earlier one when it starts
    from epoch 0 (no ``last`` checkpoint), all but the checkpoint's run when it resumes. Each is tagged
    ``superseded``, ended KILLED if it was still RUNNING (its process died), then deleted, so that the trial keeps
    one child run. Returns their ids."""
    from mlflow import MlflowClient

    keep = None
    if last.is_file():
        readable, keep = _checkpoint_run_id(last)
        if not readable:
            return []  # keep everything: the resumed run cannot be told apart
    client = MlflowClient(uri)
    experiment_id = client.get_run(parent_run_id).info.experiment_id
    query = f"tags.mlflow.parentRunId = '{parent_run_id}' and tags.trial_id = '{trial_id}'"
    runs = [r for r in client.search_runs([experiment_id], query, max_results=1000) if r.info.run_id != keep]
    for run in runs:
        supersede_run(client, run)
    return [r.info.run_id for r in runs]


def supersede_run(client: MlflowClient, run: Run) -> None:
    """Tag the child ``run`` (an MLflow Run of an attempt that another replaced) ``superseded``, end it KILLED if it
    is still RUNNING (its process died), and delete it."""
    client.set_tag(run.info.run_id, "superseded", SUPERSEDED_TAG)
    if run.info.status == "RUNNING":
        client.set_terminated(run.info.run_id, status="KILLED")
    client.delete_run(run.info.run_id)


def _train_and_report(
    config: str,
    overrides: list[str],
    checkpoint_every: int,
    objective: dict[str, float] | None,
    report,
    run_tags: dict[str, str] | None = None,
    main: bool = True,
) -> None:
    """`train` with an ``on_epoch_end`` that calls ``report(metrics, checkpoint=...)``: ``tune.report`` in a
    single-process trial, ``ray.train.report`` on every worker of a distributed one (rank 0 with the checkpoint).
    ``run_tags``: tags the MLflow run is created with; ``main``: this is the rank that writes the trial's
    `ATTEMPTS_LOG` and `DONE_MARKER`."""
    from ray.tune import Checkpoint

    from pico_dist.io import atomic_write
    from pico_dist.train.config import load_config
    from pico_dist.train.loop import EpochEnd, train

    cfg = load_config(config, overrides)
    out_dir = Path(cfg.train.output.dir)
    _reset_accelerate_state()

    def on_epoch_end(e: EpochEnd) -> None:
        metrics = {**e.logs, "epoch": float(e.epoch), "improved": float(e.improved)}
        if objective:
            metrics["objective"] = objective_value(objective, e.logs)
        due = checkpoint_every > 0 and ((e.epoch + 1) % checkpoint_every == 0 or e.stopping)
        reported = checkpoint_to_report(e.checkpoint_dir) if due and e.is_main_process else None
        checkpoint = Checkpoint.from_directory(str(reported)) if reported else None
        if main and e.is_main_process:  # after the epoch's checkpoint is written
            log_attempt_event(out_dir, "epoch", epoch=e.epoch)
        report(metrics, checkpoint=checkpoint)

    start = time.perf_counter()
    with _run_context(run_tags or {}):
        result = train(cfg, on_epoch_end=on_epoch_end)
    final = {**_final_metrics(result), "train_s": time.perf_counter() - start}
    if objective:  # the best epoch's value, so that a search that reads the last result sees the run's best
        best = {k.removeprefix("best/"): v for k, v in final.items() if k.startswith("best/")}
        final["objective"] = objective_value(objective, best)
    if main:
        marker = json.dumps({"metrics": final, "pid": os.getpid(), "time": time.time()}, indent=1)
        atomic_write(out_dir / DONE_MARKER, lambda f: f.write(marker.encode()))
        log_attempt_event(out_dir, "done", epochs=len(result.history))
    report(final, checkpoint=None)


@contextmanager
def env_var(name: str, value: str | None) -> Iterator[None]:
    """``$name`` set to ``value`` meanwhile (None: left as it is), then put back as it was; the rest of the
    environment is not touched."""
    before = os.environ.get(name)
    if value is not None:
        os.environ[name] = value
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = before


def _run_context(tags: dict[str, str]) -> AbstractContextManager[None]:
    """``$MLFLOW_RUN_CONTEXT`` set to ``tags`` meanwhile: MLflow creates a new run with them (a reused Tune actor runs
    several trials in one process, so the variable is put back afterwards)."""
    return env_var("MLFLOW_RUN_CONTEXT", json.dumps(tags) if tags else None)


def _reset_accelerate_state() -> None:
    """Forget the previous trial's Accelerate singletons (a reused Tune actor runs several trials in one process,
    and their settings, e.g. mixed precision, may differ). Ray Train's process group, if any, is left alone."""
    from accelerate.state import AcceleratorState, GradientState

    AcceleratorState._reset_state(reset_partial_state=False)
    GradientState._reset_state()


def _worker_loop(config: dict[str, Any]) -> None:
    """A Ray Train worker: the same `train`, reporting through ``ray.train.report`` (every rank, rank 0's
    metrics and checkpoint reach Tune through `TuneReportCallback`)."""
    import ray.train

    _train_and_report(
        config["config"],
        config["overrides"],
        config["checkpoint_every"],
        config["objective"],
        report=ray.train.report,
        run_tags=config["run_tags"],
        main=ray.train.get_context().get_world_rank() == 0,
    )


def _run_distributed(overrides: list[str], spec: TrialSpec, out_dir: Path, run_tags: dict[str, str]) -> None:
    """A trial with several workers: a Ray Train V2 `TorchTrainer` launched from this Tune trial."""
    import ray.train
    from ray.train.torch import TorchTrainer
    from ray.tune.integration.ray_train import TuneReportCallback

    use_gpu = spec.gpus_per_worker > 0
    resources = {"CPU": spec.cpus_per_worker, **({"GPU": spec.gpus_per_worker} if use_gpu else {})}
    trainer = TorchTrainer(
        _worker_loop,
        train_loop_config={
            "config": spec.config,
            "overrides": overrides,
            "checkpoint_every": spec.checkpoint_every,
            "objective": spec.objective,
            "run_tags": run_tags,
        },
        scaling_config=ray.train.ScalingConfig(
            num_workers=spec.workers_per_trial, use_gpu=use_gpu, resources_per_worker=resources
        ),
        run_config=ray.train.RunConfig(
            name=out_dir.name,
            storage_path=str(Path(spec.sweep_dir).resolve() / "tune" / "train"),
            # ray.train binds RunConfig to Train v2's (callbacks: UserCallback) at import time, as
            # RAY_TRAIN_V2_ENABLED (default on) says; mypy reads the v1 binding, whose callbacks are Tune's.
            callbacks=[TuneReportCallback()],  # type: ignore[list-item]
        ),
    )
    trainer.fit()


def spec_dict(spec: TrialSpec) -> dict[str, Any]:
    """The spec as plain values (for sweep.json)."""
    return asdict(spec)
