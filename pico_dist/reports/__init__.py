"""Reports: our metrics beside the PICO paper's published figures (tables as Markdown/CSV, PNG plots).

``import pico_dist.reports`` imports no torch, cv2, shapely or matplotlib (tested): matplotlib is imported by the
plot functions, cv2 by `pico_dist.reports.pose_grid` only.

Layer: losses/metrics. May import: metrics.
"""

from pico_dist.reports.plots import error_decomposition_plot, training_curves_plot
from pico_dist.reports.published import (
    ABLATION_SOURCE,
    ERROR_ANALYSIS_SOURCE,
    RESULTS_SOURCE,
    published_ablation,
    published_error_analysis,
    published_results,
    split_key,
)
from pico_dist.reports.tables import (
    PAPER_ABLATION_ROWS,
    THIS_RUN,
    ablation_table,
    error_analysis_table,
    results_table,
    to_markdown,
    write_csv,
    write_table,
)

__all__ = [
    "ABLATION_SOURCE",
    "ERROR_ANALYSIS_SOURCE",
    "PAPER_ABLATION_ROWS",
    "RESULTS_SOURCE",
    "THIS_RUN",
    "ablation_table",
    "error_analysis_table",
    "error_decomposition_plot",
    "published_ablation",
    "published_error_analysis",
    "published_results",
    "results_table",
    "split_key",
    "to_markdown",
    "training_curves_plot",
    "write_csv",
    "write_table",
]
