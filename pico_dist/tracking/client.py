"""A run's MLflow record in one object (`Tracker`): params, per-step metrics, tags, dataset inputs, images,
artifacts, and links to it. Only the main process of a training logs.

Where it logs is `pico_dist.tracking.uri`; the experiment and the links are `pico_dist.tracking.ui`'s; what is logged
after the run starts goes through the run's outbox (`pico_dist.tracking.outbox`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pico_dist.tracking import auth
from pico_dist.tracking.datasets import dataset_input
from pico_dist.tracking.outbox import OUTBOX_DIRNAME, Outbox
from pico_dist.tracking.ui import browse_lines, ensure_experiment
from pico_dist.tracking.uri import check_tracking_uri, resolve_tracking_uri


class Tracker:
    """A thin MLflow run: params, per-step metrics, tags, dataset inputs, images, artifacts. ``enabled=False`` makes
    every call a no-op. ``run_id`` continues an existing run (a resumed training); ``parent_run_id`` nests a new run
    under a parent (a sweep's trial under the sweep's run). ``system_metrics`` is ``log_system_metrics`` of
    ``mlflow.start_run`` (`pico_dist.tracking.facts.resolve_system_metrics`), sampled every
    ``system_metrics_interval_s`` (None: MLflow's 10 s or ``$MLFLOW_SYSTEM_METRICS_SAMPLING_INTERVAL``). The run is
    created while its store answers; what is logged after goes through an outbox (`pico_dist.tracking.outbox`) that
    outlives an outage, and ``outbox_dir`` (default ``./tracking-outbox``) gets what the store has not taken by
    `end`."""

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
        self.uri: str | None = None
        if not enabled:
            return
        self.uri = resolve_tracking_uri(uri)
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
        ``evaluation``) and extra input tags (`pico_dist.tracking.datasets.dataset_input`). A duplicate-key answer
        (two trials inserting the same split at once: `pico_dist.tracking.outbox.is_duplicate_key`) is sent again
        by the outbox."""
        if self._outbox is not None:
            self._outbox.log_dataset(*dataset_input(name, digest, source, context, tags))

    def log_image(self, image: np.ndarray, key: str, step: int) -> None:
        """An image (H,W,3) uint8 RGB under ``key`` at ``step`` (the run's Images tab, with a step slider)."""
        if self._outbox is not None:
            self._outbox.log_image(image, key, step)

    def browse_lines(self, what: str = "run") -> list[str]:
        """`browse_lines` of this run (call before `end`); empty when tracking is off."""
        if not self.enabled or self.uri is None or self.experiment_id is None or self.run_id is None:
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
