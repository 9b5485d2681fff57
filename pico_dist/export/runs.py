"""Which MLflow run to export, its checkpoint, and logging the export back to it (ONNX flavour, registry alias).

A run is named by id, or found as the best finished run of an experiment by one logged metric (``val/loss`` min,
``test/LND/add_10`` max, ...): every run of the experiment is a candidate, so the best child of a sweep (its trials
are nested runs of the sweep's experiment) is found the same way; runs without the metric or without a checkpoint
are passed over. The checkpoint is the run's ``best_checkpoint`` tag when that file exists here, else its
``checkpoints/best.pt`` artifact, downloaded.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pico_dist.tracking.auth import explain_denied_writes

CHECKPOINT_ARTIFACT = "checkpoints/best.pt"


@dataclass(frozen=True)
class ChosenRun:
    run_id: str
    experiment_id: str
    run_name: str | None
    metric: str | None
    value: float | None


def _client(tracking_uri: str):
    from mlflow import MlflowClient

    return MlflowClient(tracking_uri=tracking_uri)


def best_run(tracking_uri: str, experiment: str, metric: str, mode: str = "min", max_runs: int = 1000) -> ChosenRun:
    """The finished run of ``experiment`` (children of sweeps included) with the lowest (``min``) or highest
    (``max``) last value of ``metric`` that has a checkpoint."""
    if mode not in ("min", "max"):
        raise ValueError(f"--mode must be min or max, got {mode!r}")
    client = _client(tracking_uri)
    exp = client.get_experiment_by_name(experiment)
    if exp is None:
        names = sorted(e.name for e in client.search_experiments())
        raise KeyError(
            f"experiment {experiment!r} does not exist at {tracking_uri} (found: {', '.join(names) or 'none'})"
        )
    order = f"metrics.`{metric}` {'ASC' if mode == 'min' else 'DESC'}"
    runs = client.search_runs(
        [exp.experiment_id], "attributes.status = 'FINISHED'", order_by=[order], max_results=max_runs
    )
    scored = [r for r in runs if metric in r.data.metrics and has_checkpoint(client, r)]
    if not scored:
        raise KeyError(
            f"experiment {experiment!r}: no finished run with metric {metric!r} and a checkpoint "
            f"({len(runs)} finished runs)"
        )
    r = scored[0]
    return ChosenRun(r.info.run_id, exp.experiment_id, r.info.run_name, metric, r.data.metrics[metric])


def named_run(tracking_uri: str, run_id: str) -> ChosenRun:
    from mlflow.exceptions import MlflowException

    try:
        r = _client(tracking_uri).get_run(run_id)
    except MlflowException as e:
        raise KeyError(f"run {run_id!r} not found at {tracking_uri} ({str(e).splitlines()[0]})") from e
    return ChosenRun(r.info.run_id, r.info.experiment_id, r.info.run_name, None, None)


def has_checkpoint(client, run) -> bool:
    tag = run.data.tags.get("best_checkpoint")
    if tag and Path(tag).is_file():
        return True
    return any(f.path == CHECKPOINT_ARTIFACT for f in client.list_artifacts(run.info.run_id, "checkpoints"))


def tagged_checkpoint(tracking_uri: str, run_id: str) -> Path | None:
    """The file of the run's ``best_checkpoint`` tag when it exists on this machine (None: download the artifact)."""
    tag = _client(tracking_uri).get_run(run_id).data.tags.get("best_checkpoint")
    return Path(tag) if tag and Path(tag).is_file() else None


def run_checkpoint(tracking_uri: str, run_id: str, download_dir: str | Path) -> Path:
    """The run's best checkpoint: the ``best_checkpoint`` tag's file when it exists, else the artifact, downloaded
    into ``download_dir``."""
    client = _client(tracking_uri)
    run = client.get_run(run_id)
    tag = run.data.tags.get("best_checkpoint")
    if tag and Path(tag).is_file():
        return Path(tag)
    if not has_checkpoint(client, run):
        raise FileNotFoundError(
            f"run {run_id}: no checkpoint (tag best_checkpoint {tag or 'absent'}, no artifact {CHECKPOINT_ARTIFACT})"
        )
    Path(download_dir).mkdir(parents=True, exist_ok=True)
    return Path(client.download_artifacts(run_id, CHECKPOINT_ARTIFACT, str(download_dir)))


def log_export(
    tracking_uri: str,
    run_id: str,
    model_dir: Path,
    files: dict[str, Path],
    metrics: dict[str, float],
    model_name: str,
    alias: str = "champion",
) -> dict[str, Any]:
    """Log the export to run ``run_id``: the folder's small files (``model.json``, the checks' reports, the model
    points, ``detector.onnx``) as artifacts under ``export/``; each pose graph in ``files`` (name -> path; ``pose``
    first) with MLflow's ONNX flavour (``onnx_<name>``, with those files as extra files, so that a registered version
    is a whole real-time folder), registered as ``model_name`` (INT8: ``<model_name>-int8``) with ``alias`` set on
    the new version. Returns {registered name: version}. A login the server refuses (401, 403) is one line
    (`pico_dist.tracking.auth.explain_denied_writes`)."""
    os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")  # one bar per extra file otherwise
    import mlflow
    import onnx

    mlflow.set_tracking_uri(tracking_uri)
    client = _client(tracking_uri)
    extra = [str(p) for p in sorted(model_dir.iterdir()) if p.suffix in (".json", ".npy") or p.name == "detector.onnx"]
    versions: dict[str, Any] = {}
    experiment = client.get_experiment(client.get_run(run_id).info.experiment_id).name
    with explain_denied_writes(tracking_uri, experiment), mlflow.start_run(run_id=run_id):
        for extra_file in extra:  # the pose graphs go in once, as models
            mlflow.log_artifact(extra_file, artifact_path="export")
        mlflow.log_metrics(metrics)
        for name, path in files.items():
            registered = model_name if name == "pose" else f"{model_name}-{name.removeprefix('pose_')}"
            info = mlflow.onnx.log_model(
                onnx.load(str(path)),
                name=f"onnx_{name}",
                registered_model_name=registered,
                save_as_external_data=False,
                extra_files=extra,
                pip_requirements=["onnxruntime", "numpy"],
            )
            version = str(info.registered_model_version)
            client.set_registered_model_alias(registered, alias, version)
            versions[registered] = version
        mlflow.set_tags({"export_dir": str(model_dir.resolve()), "registered_model": model_name})
    return versions
