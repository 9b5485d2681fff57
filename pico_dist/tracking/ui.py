"""How MLflow's UI shows this project's runs: the experiment's kind, and the links printed to a run.

The MLflow UI (3.x) opens an experiment on its GenAI overview unless told otherwise: experiments made here carry
the tag ``mlflow.experimentKind=custom_model_development`` ("Machine learning"), and every printed link asks for
``workflowType=machine_learning`` (the 3.18 UI follows the URL's ``workflowType``, else the browser's last choice,
GenAI by default) and points at the runs table or the run itself.
"""

from __future__ import annotations

import shlex
from pathlib import Path
from urllib.parse import quote, urlencode

from pico_dist.tracking.uri import check_tracking_uri, is_server

#: The experiment tag that MLflow 3's UI reads as the experiment's kind, and the kind of a training experiment.
EXPERIMENT_KIND_TAG = "mlflow.experimentKind"
ML_EXPERIMENT_KIND = "custom_model_development"
#: The UI query that shows an experiment as a machine-learning one (runs, metrics, charts) instead of GenAI.
ML_WORKFLOW_QUERY = {"workflowType": "machine_learning"}
#: Where ``mlflow ui`` serves by default.
MLFLOW_UI_URL = "http://127.0.0.1:5000"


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
