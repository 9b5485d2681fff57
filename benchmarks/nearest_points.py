"""The KD-tree behind ADD-S and the symmetry search: CPU seconds of the nearest-neighbour queries of ADD-S on a
procedural instrument's 30,000 model points, with scipy's cKDTree (one thread and all cores) and with pykdtree
(`pico_dist.geometry.nearest`, one thread), the query points in the tree's leaf order or in the file's; and the
CPU seconds of `adds_distance_mm` itself. The predictions are the ground truth turned and shifted by a fixed error
(a good, a middling and a poor model) and the mean pose of the frames (the evaluation's baseline). Both trees give
the same neighbours (``max_abs_diff_mm``).

    python benchmarks/nearest_points.py [--frames 16] [--repeats 3] [--out benchmarks/results/nearest_points.json]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from _results import write_result
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from pico_dist.constants import official_K
from pico_dist.geometry.nearest import leaf_order, nearest, point_tree
from pico_dist.metrics import adds_distance_mm
from pico_dist.synth.generator import frame_rng
from pico_dist.synth.instrument import build_instrument
from pico_dist.synth.poses import PoseRejected, sample_pose

#: (name, rotation error deg, translation error mm) of the predictions; ``None``: the frames' mean pose.
PREDICTIONS = [("good (2 deg, 1 mm)", 2.0, 1.0), ("middling (15 deg, 5 mm)", 15.0, 5.0),
               ("poor (60 deg, 20 mm)", 60.0, 20.0), ("mean pose (the baseline)", None, None)]  # fmt: skip


def ground_truth(tool: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(R (n,3,3), t (n,3) mm): poses of the synthetic set's prior for ``tool``."""
    inst, K = build_instrument(tool), official_K(tool)
    R, t = [], []
    index = 0
    while len(R) < n:
        try:
            R_i, t_i, _ = sample_pose(frame_rng(0, tool, "TEST", index), K, inst)
            R.append(R_i)
            t.append(t_i)
        except PoseRejected:
            pass
        index += 1
    return np.stack(R), np.stack(t)


def predictions(R_gt: np.ndarray, t_gt: np.ndarray, rot_deg: float | None, trans_mm: float | None, seed: int = 0):
    """Each ground-truth pose turned by ``rot_deg`` about a random axis and shifted by ``trans_mm`` in a random
    direction; ``None``: every frame gets the mean pose."""
    if rot_deg is None or trans_mm is None:
        R = Rotation.from_matrix(R_gt).mean().as_matrix()
        return np.broadcast_to(R, R_gt.shape).copy(), np.broadcast_to(t_gt.mean(axis=0), t_gt.shape).copy()
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(len(R_gt), 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    turn = Rotation.from_rotvec(axes * np.radians(rot_deg)).as_matrix()
    shift = rng.normal(size=(len(t_gt), 3))
    shift *= trans_mm / np.linalg.norm(shift, axis=1, keepdims=True)
    return turn @ R_gt, t_gt + shift


def cpu_s(fn, repeats: int) -> tuple[float, object]:
    """Median CPU seconds (this process, all its threads) of ``fn()`` over ``repeats`` calls, and its result."""
    samples, result = [], None
    for _ in range(repeats):
        t0 = time.process_time()
        result = fn()
        samples.append(time.process_time() - t0)
    return statistics.median(samples), result


def queries(model: np.ndarray, R_p, t_p, R_g, t_g) -> list[np.ndarray]:
    """ADD-S's query points of each frame: the ground-truth points in the predicted model frame."""
    return [((model @ R_g[i].T + t_g[i]) - t_p[i]) @ R_p[i] for i in range(len(R_p))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tool", default="LND")
    parser.add_argument("--frames", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=3, help="calls per figure (the median is kept)")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "nearest_points.json"))
    args = parser.parse_args()

    points = build_instrument(args.tool).joint_points
    ordered = leaf_order(points)
    R_g, t_g = ground_truth(args.tool, args.frames)
    scipy_tree = cKDTree(ordered, leafsize=32, balanced_tree=False)  # what pico_dist.metrics used before
    trees = {
        "scipy cKDTree, 1 thread": (scipy_tree, 1),
        f"scipy cKDTree, all {os.cpu_count()} cores (workers=-1)": (scipy_tree, -1),
        "pykdtree, 1 thread": (point_tree(ordered), None),
    }
    rows = []
    for name, rot_deg, trans_mm in PREDICTIONS:
        R_p, t_p = predictions(R_g, t_g, rot_deg, trans_mm)
        row: dict = {"predictions": name, "cpu_s": {}}
        found = {}
        for order, model in (("leaf order", ordered), ("file order", points)):
            xs = queries(model, R_p, t_p, R_g, t_g)
            for tree_name, (tree, workers) in trees.items():
                if order == "file order" and workers == -1:
                    continue
                if workers is None:
                    run = lambda t=tree, xs=xs: [nearest(t, x)[0] for x in xs]  # noqa: E731
                else:
                    run = lambda t=tree, xs=xs, w=workers: [t.query(x, k=1, workers=w)[0] for x in xs]  # noqa: E731
                seconds, found[tree_name] = cpu_s(run, args.repeats)
                row["cpu_s"][f"{tree_name}, {order}"] = round(seconds, 3)
        ref = np.concatenate(found["scipy cKDTree, 1 thread"])
        row["max_abs_diff_mm"] = float(np.abs(np.concatenate(found["pykdtree, 1 thread"]) - ref).max())
        seconds, _ = cpu_s(lambda R_p=R_p, t_p=t_p: adds_distance_mm(R_p, t_p, R_g, t_g, points), args.repeats)
        row["cpu_s"]["adds_distance_mm (pico_dist.metrics)"] = round(seconds, 3)
        rows.append(row)
        print(f"{name}: {row['cpu_s']}", file=sys.stderr)
    write_result(
        {
            "what": f"CPU seconds of ADD-S's nearest-neighbour queries: {args.frames} frames of {len(points)} "
            f"model points ({args.tool}), median of {args.repeats} calls; OMP_NUM_THREADS="
            f"{os.environ.get('OMP_NUM_THREADS', 'unset')}",
            "rows": rows,
        },
        args.out,
    )


if __name__ == "__main__":
    main()
