"""Many trials logging at once into a real MLflow server on a real PostgreSQL (the store of docker/ and k8s/): every
row arrives and no call fails. The load is benchmarks/tracking_load.py, also timed by benchmarks/tracking_stores.py."""

from __future__ import annotations

import sys

import pytest
from helpers import ROOT

sys.path.insert(0, str(ROOT / "benchmarks"))
from tracking_load import DATASET, PARAMS, TAGS, run_at_once  # noqa: E402

PROCESSES, STEPS, METRICS = 8, 200, 20


@pytest.mark.slow
def test_eight_runs_at_once_all_arrive_on_postgresql(shared_mlflow, mlflow_experiment) -> None:
    from mlflow import MlflowClient

    load = run_at_once(shared_mlflow.uri, PROCESSES, STEPS, METRICS, mlflow_experiment)
    failed = [e for run in load["runs"] for e in run["failed"]]
    assert failed == [], failed[:3]  # zero failed calls reached the caller
    client = MlflowClient(shared_mlflow.uri)
    rows = 0
    for run in load["runs"]:
        got = client.get_run(run["run_id"])
        assert got.info.status == "FINISHED"
        assert len(got.data.params) == PARAMS and sum(k.startswith("t") for k in got.data.tags) == TAGS
        for j in range(METRICS):
            history = client.get_metric_history(run["run_id"], f"m{j:02d}")
            assert sorted(m.step for m in history) == list(range(STEPS))  # every step, once
            rows += len(history)
        (dataset,) = got.inputs.dataset_inputs  # the one shared input, linked to every run
        assert (dataset.dataset.name, dataset.dataset.digest) == (DATASET["name"], DATASET["digest"])
        assert [a.path for a in client.list_artifacts(run["run_id"])] == [f"artifact-{run['index']}.txt"]
    assert rows == PROCESSES * STEPS * METRICS  # 32,000 metric rows
