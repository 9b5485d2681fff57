"""The synthetic pose priors: their ranges and the mean-pose baseline's rotation error on each, written as JSON.

For each prior (``surgripe``, ``wide``) and tool, draws poses the way ``pico-dist synth`` does (`accept_pose`: the
prior's draws and the generator's rejections — shaft and image bounds, joint too small or hidden by its shaft —
without shading the frames), takes the mean
"TRAIN" pose as the baseline (`mean_training_pose`: the rotation nearest the mean rotation) and reports its
rotation error on independent "TEST" poses: the official error and the error to the nearer of the pose and its
twin turned 180° about the joint's axis (what a symmetric joint would allow).

    python benchmarks/pose_priors.py [--train 1000] [--test 500]
"""

from __future__ import annotations

import argparse
import platform
from pathlib import Path

import numpy as np
import torch
from _results import write_result
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from pico_dist.constants import official_K
from pico_dist.geometry.rotations import project_to_so3
from pico_dist.metrics import rot_error_deg, rot_error_sym_deg
from pico_dist.synth.generator import accept_pose, frame_rng
from pico_dist.synth.instrument import build_instrument
from pico_dist.synth.poses import POSE_PRIORS, prior_ranges


def draw(prior: str, tool: str, split: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n poses of ``prior``: (R (n,3,3), t (n,3) mm), frame i from the generator's per-frame seed."""
    inst, K = build_instrument(tool), official_K(tool)
    poses = [accept_pose(frame_rng(0, tool, split, i), inst, K, prior) for i in tqdm(range(n), desc=f"{prior} {tool}")]
    return np.stack([p.R for p in poses]), np.stack([p.t for p in poses])


def baseline(prior: str, tool: str, n_train: int, n_test: int) -> dict:
    R_train, t_train = draw(prior, tool, "TRAIN", n_train)
    R_test, t_test = draw(prior, tool, "TEST", n_test)
    R_mean = project_to_so3(torch.from_numpy(R_train.mean(0))).numpy()
    base = np.broadcast_to(R_mean, R_test.shape)
    twin = np.stack([np.eye(3), Rotation.from_euler("z", 180, degrees=True).as_matrix()])
    euler = Rotation.from_matrix(R_test).as_euler("ZXY", degrees=True)
    return {
        "baseline_rot_error_deg": float(rot_error_deg(base, R_test).mean()),
        "baseline_rot_error_up_to_twin_deg": float(rot_error_sym_deg(base, R_test, twin).mean()),
        "z_mm_range": [float(t_test[:, 2].min()), float(t_test[:, 2].max())],
        "camera_rotation_spread_deg": float(np.degrees(Rotation.from_matrix(R_test).magnitude()).std()),
        "camera_euler_zxy_std_deg": [float(v) for v in euler.std(0)],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train", type=int, default=1000)
    parser.add_argument("--test", type=int, default=500)
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "pose_priors.json"))
    args = parser.parse_args()
    result = {
        "what": "mean-pose baseline rotation error on each synthetic pose prior (poses drawn, not rendered)",
        "train_poses": args.train,
        "test_poses": args.test,
        "machine": platform.machine(),
        "priors": {
            prior: {
                "ranges": prior_ranges(prior),
                **{t: baseline(prior, t, args.train, args.test) for t in ("LND", "MBF")},
            }
            for prior in POSE_PRIORS
        },
    }
    write_result(result, args.out)


if __name__ == "__main__":
    main()
