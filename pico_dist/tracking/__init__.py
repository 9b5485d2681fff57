"""Tracking: where the training's records go (MLflow), and what makes them trustworthy on a cluster.

- `uri`: the tracking URI (config, ``$MLFLOW_TRACKING_URI``, the default sqlite file) and whether its store can take
  a run, checked before any work;
- `client`: `Tracker`, a run's params, metrics, tags, dataset inputs, images and artifacts;
- `ui`: experiments the MLflow UI opens as machine learning, and the links printed to a run;
- `datasets`: a data split as a run's dataset input, and the duplicate-key answer two runs logging it at once get;
- `facts`: what a run records about where it ran (versions, host, git commit) and its system metrics;
- `run_names`: names that say what a run is;
- `server`: a local ``mlflow server`` and free ports; `watchdog`: stops such a server when its starter dies;
- `outbox`: logging that outlives its server; `auth`: credentials for a server that lets in only its users.

The records flow here from the train loop, the sweeps, the export and the CLI; tracking knows none of them.

Layer: tracking. May import: errors.
"""
