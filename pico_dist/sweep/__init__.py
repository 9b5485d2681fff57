"""Ray Tune sweeps over the training function `pico_dist.train.loop.train` (the one ``train.py`` runs).

- `space`: the paper's ablation grid and the loss-weight search space, as dotted config keys, and a space in words.
- `trial`: the Tune trainable — one trial is one `train` run (one process, or a Ray Train `TorchTrainer` of
  several workers), reporting every epoch's metrics and checkpoint to Tune and resuming from its last checkpoint.
- `driver`: Ray (local, an existing cluster or `ray submit`), the MLflow parent run and tracking server, the Tuner
  (fit or restore), the summary of every trial.
- `report`: the Table 2 layout (mean ± std over seeds beside the published ablation), paired comparisons with
  `rt`, CSV / Markdown / a plot; rebuilt from Tune's results or from MLflow alone.

The entry points are ``sweeps/ablation.py``, ``sweeps/loss_weights.py`` and ``sweeps/report.py``.

Layer: sweep. May import: arguments, data, errors, io, losses, reports, synth, tracking, train.
"""
