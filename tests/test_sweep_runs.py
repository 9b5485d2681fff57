"""A sweep's child runs at its end (pico_dist.sweep.driver.close_unfinished_children), on the session's real MLflow
server: each trial keeps one child run, whatever order its attempts' runs reached the server in.

The whole path (a killed driver, its trials' attempts, the resumed sweep) is tests/test_sweep_driver_kill.py.
"""

from __future__ import annotations

from mlflow import MlflowClient
from mlflow.entities import ViewType

from pico_dist.sweep.driver import close_unfinished_children
from pico_dist.sweep.trial import SUPERSEDED_TAG
from pico_dist.tracking.ui import ensure_experiment


def test_a_late_run_of_a_replaced_attempt_is_deleted_and_a_stopped_trials_run_is_kept(
    shared_mlflow, mlflow_experiment
) -> None:
    client = MlflowClient(shared_mlflow.uri)
    experiment_id = ensure_experiment(shared_mlflow.uri, mlflow_experiment)
    parent = client.create_run(experiment_id, tags={"sweep": "true"}).info.run_id

    def child(trial_id: str, status: str | None) -> str:
        run_id = client.create_run(experiment_id, tags={"mlflow.parentRunId": parent, "trial_id": trial_id}).info.run_id
        if status is not None:
            client.set_terminated(run_id, status=status)
        return run_id

    finished = child("t0", "FINISHED")  # the attempt that ran to its end
    late = child("t0", None)  # an earlier attempt's run, left RUNNING, that its restart did not see
    stopped = child("t1", None)  # the only run of a trial the scheduler stopped
    failed = child("t2", "FAILED")
    unrelated = client.create_run(experiment_id).info.run_id  # not a child of this sweep

    assert sorted(close_unfinished_children(shared_mlflow.uri, parent)) == sorted([late, stopped])
    runs = {r.info.run_id: r for r in client.search_runs([experiment_id], "", run_view_type=ViewType.ALL)}
    assert runs[late].info.lifecycle_stage == "deleted" and runs[late].info.status == "KILLED"
    assert runs[late].data.tags["superseded"] == SUPERSEDED_TAG
    assert runs[stopped].info.lifecycle_stage == "active" and runs[stopped].info.status == "KILLED"
    assert "stopped" in runs[stopped].data.tags and "superseded" not in runs[stopped].data.tags
    assert [runs[r].info.status for r in (finished, failed, unrelated)] == ["FINISHED", "FAILED", "RUNNING"]
    active = [r for r in runs.values() if r.data.tags.get("mlflow.parentRunId") == parent]
    assert sorted(r.data.tags["trial_id"] for r in active if r.info.lifecycle_stage == "active") == ["t0", "t1", "t2"]
