"""Self-similarity and symmetry groups of model points (pico_dist.geometry.symmetry), the procedural joints'
asymmetry, and the synthetic pose priors (pico_dist.synth.poses)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import random_rotations, rot_z
from scipy.spatial.transform import Rotation

from pico_dist.constants import official_K
from pico_dist.geometry.symmetry import (
    nn_residual_mm,
    rotation_grid,
    sampling_floor_mm,
    self_similarity,
    symmetry_group,
)
from pico_dist.synth.generator import frame_rng
from pico_dist.synth.instrument import build_instrument
from pico_dist.synth.poses import (
    SURGRIPE_CONE_DEG,
    SURGRIPE_ENTRY,
    SURGRIPE_ROLL_DEG,
    SURGRIPE_WRIST_DEG,
    SURGRIPE_Z_MM,
    PoseRejected,
    sample_pose,
)


def box_surface(n: int, extents_mm=(12.0, 6.0, 3.0), seed: int = 0) -> np.ndarray:
    """(n,3) points on the surface of a box centred at the origin, area-weighted: symmetric under the identity
    and the 180° turns about x, y and z (its extents differ, so nothing else)."""
    rng = np.random.default_rng(seed)
    e = np.asarray(extents_mm, dtype=np.float64) / 2
    areas = np.array([e[1] * e[2], e[0] * e[2], e[0] * e[1]])
    axis = rng.choice(3, size=n, p=areas / areas.sum())
    pts = rng.uniform(-1.0, 1.0, size=(n, 3)) * e
    pts[np.arange(n), axis] = rng.choice([-1.0, 1.0], size=n) * e[axis]
    return pts


def knobbed_box(n: int, seed: int = 0) -> np.ndarray:
    """The box of `box_surface` with a knob on one corner of its +x face: no symmetry but the identity."""
    rng = np.random.default_rng(seed + 1)
    knob = rng.uniform(-0.5, 0.5, size=(n // 6, 3)) * [2.0, 2.0, 2.0] + [7.0, 2.0, 1.0]
    return np.vstack([box_surface(n - len(knob), seed=seed), knob])


def test_residual_of_identity_is_zero_and_of_a_turn_is_positive() -> None:
    pts = knobbed_box(6000)
    res = nn_residual_mm(pts, np.stack([np.eye(3), rot_z(90.0)]))
    assert res[0] == 0.0 and res[1] > 0.5


def test_rotation_grid_holds_only_rotations_of_at_least_the_minimum_angle() -> None:
    R = rotation_grid(30.0, n_axes=50, angle_step_deg=10.0)
    angles = np.degrees(np.linalg.norm(Rotation.from_matrix(R).as_rotvec(), axis=1))
    assert angles.min() == pytest.approx(30.0, abs=1e-6) and angles.max() == pytest.approx(180.0, abs=1e-6)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


def test_symmetry_group_of_a_box_is_its_four_half_turns() -> None:
    pts = box_surface(6000)
    G = symmetry_group(pts, n_axes=200, angle_step_deg=6.0)
    assert len(G) == 4
    np.testing.assert_allclose(G[0], np.eye(3))
    expected = [np.diag(d) for d in ([1, -1, -1], [-1, 1, -1], [-1, -1, 1])]
    for E in expected:  # each half-turn found, to within a degree
        assert min(np.degrees(Rotation.from_matrix(g @ E.T).magnitude()) for g in G[1:]) < 1.0
    # and each maps the points onto themselves as well as the sampling allows
    assert nn_residual_mm(pts, G).max() < 2 * sampling_floor_mm(pts)


def test_symmetry_group_of_an_asymmetric_shape_is_the_identity_alone() -> None:
    G = symmetry_group(knobbed_box(6000), n_axes=200, angle_step_deg=6.0)
    assert G.shape == (1, 3, 3)
    np.testing.assert_allclose(G[0], np.eye(3))


def test_self_similarity_finds_the_half_turn_of_a_box_and_not_of_a_knobbed_one() -> None:
    box = self_similarity(box_surface(6000), n_axes=200, angle_step_deg=6.0)
    assert box.angle_deg == pytest.approx(180.0, abs=1.0)
    assert box.residual_mm < 2 * box.floor_mm
    knob = self_similarity(knobbed_box(6000), n_axes=200, angle_step_deg=6.0)
    assert knob.residual_mm > 3 * knob.floor_mm


def test_self_similarity_is_invariant_to_a_rigid_motion_of_the_points() -> None:
    pts = knobbed_box(8000)
    R = random_rotations(3)[0]
    a = self_similarity(pts, n_axes=150, angle_step_deg=8.0)
    b = self_similarity(pts @ R.T + [5.0, -3.0, 40.0], n_axes=150, angle_step_deg=8.0)
    assert b.residual_mm == pytest.approx(a.residual_mm, rel=0.15)


@pytest.mark.parametrize("tool", ["LND", "MBF"])
def test_procedural_joint_is_not_self_similar(tool: str) -> None:
    """Issue 7: the smallest residual over rotations of at least 30° is at least 0.25 mm (2 px at 100 mm)."""
    s = self_similarity(build_instrument(tool).joint_points)
    print(f"\n{tool}: self-similarity {s.residual_mm:.3f} mm at {s.angle_deg:.0f}° about {np.round(s.axis, 2)}")
    assert s.residual_mm >= 0.25
    assert len(symmetry_group(build_instrument(tool).joint_points)) == 1


def _prior_samples(prior: str, tool: str, n: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    inst, K = build_instrument(tool), official_K(tool)
    rng = frame_rng(0, tool, "TRAIN", 7)
    out = []
    while len(out) < n:
        try:
            out.append(sample_pose(rng, K, inst, prior))
        except PoseRejected:
            continue
    return out


@pytest.mark.parametrize("tool", ["LND", "MBF"])
def test_surgripe_prior_keeps_to_its_ranges(tool: str) -> None:
    entry = np.asarray(SURGRIPE_ENTRY[tool]) / np.linalg.norm(SURGRIPE_ENTRY[tool])
    for R, t, R_shaft in _prior_samples("surgripe", tool, 60):
        assert SURGRIPE_Z_MM[0] <= t[2] <= SURGRIPE_Z_MM[1]
        prox = -R_shaft[:, 2]
        assert np.degrees(np.arccos(np.clip(prox @ entry, -1, 1))) <= SURGRIPE_CONE_DEG + 1e-6
        roll, pitch, yaw = np.degrees(Rotation.from_matrix(R_shaft.T @ R).as_euler("ZXY"))
        assert abs(roll) <= SURGRIPE_ROLL_DEG + 1e-6  # so the 180° twin (roll ± 180°) never occurs
        assert abs(pitch) <= SURGRIPE_WRIST_DEG + 1e-6 and abs(yaw) <= SURGRIPE_WRIST_DEG + 1e-6


def test_wide_prior_spans_any_roll_and_surgripe_is_narrower() -> None:
    def rolls(prior: str) -> np.ndarray:
        samples = _prior_samples(prior, "LND", 80)
        return np.array([Rotation.from_matrix(Rs.T @ R).as_euler("ZXY", degrees=True)[0] for R, _, Rs in samples])

    def spread_deg(prior: str) -> float:  # mean angle to the chordal mean rotation: the mean-pose baseline
        R = np.stack([s[0] for s in _prior_samples(prior, "LND", 80)])
        mean = Rotation.from_matrix(R).mean()
        return float(np.degrees((Rotation.from_matrix(R) * mean.inv()).magnitude()).mean())

    wide = rolls("wide")
    assert (np.abs(wide) > 120).any() and (np.abs(wide) < 60).any()
    assert spread_deg("surgripe") < 0.6 * spread_deg("wide")


def test_unknown_prior_is_an_error() -> None:
    with pytest.raises(ValueError, match="pose prior"):
        sample_pose(np.random.default_rng(0), official_K("LND"), build_instrument("LND"), "narrow")
