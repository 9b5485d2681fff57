"""The seven loss terms: minimum at the ground truth, known values, gradients where they must (not) flow."""

from __future__ import annotations

import math
from typing import get_args

import pytest
import torch
from helpers import one_worker, rot_z
from torch.utils.data import DataLoader

from pico_dist.data.config import DataConfig
from pico_dist.data.dataset import PICODataset
from pico_dist.data.surgripe import SurgRIPESplit
from pico_dist.losses import DECODER_TERMS, PRESETS, TERMS, LossConfig, LossPreset, terms
from pico_dist.losses.total import REGISTRY, NonFiniteLossError, compute_losses, loss_term
from pico_dist.models import PICO

pytestmark = one_worker(__name__)  # its module-scoped fixture is built once

S = 64


@pytest.fixture(scope="module")
def batch(organisers_root, tmp_path_factory) -> dict:
    split = SurgRIPESplit(organisers_root, "LND", "TRAIN")
    cfg = DataConfig(image_size=S, n_model_points=512)
    ds = PICODataset(split, indices=list(range(4)), config=cfg, cache_dir=tmp_path_factory.mktemp("cache"))
    return next(iter(DataLoader(ds, batch_size=4)))


def gt_output(batch: dict) -> dict:
    """A 'perfect' network output built from the batch's targets."""
    m = batch["mask"]
    return {
        "R": batch["R"].clone(),
        "xy": batch["xy"].clone(),
        "z": batch["z"].clone(),
        "seg_logits": (m * 2 - 1) * 50.0,
        "depth": torch.where(batch["depth"] > 0, batch["depth"], torch.full_like(batch["depth"], 80.0)),
    }


@pytest.mark.parametrize("name", ["seg", "depth", "points", "rotation", "translation_xy", "translation_z"])
def test_zero_at_ground_truth(batch, name) -> None:
    per_sample = REGISTRY[name](gt_output(batch), batch)
    assert per_sample.shape == (4,)
    assert per_sample.abs().max().item() == pytest.approx(0.0, abs=1e-4)


def test_known_perturbations(batch) -> None:
    out = gt_output(batch)
    out["R"] = torch.from_numpy(rot_z(90.0)).float() @ batch["R"]
    assert terms.loss_rotation(out, batch).mean().item() == pytest.approx(math.pi / 2, abs=1e-4)
    out = gt_output(batch)
    out["z"] = batch["z"] + 10.0  # 10 mm deeper along the same ray
    assert terms.loss_translation_z(out, batch).mean().item() == pytest.approx(0.01, rel=1e-4)
    assert terms.loss_points(out, batch).mean().item() > 0.09  # ≥ 10 mm / 100 mm (the ray is not exactly along z)
    out = gt_output(batch)
    out["xy"] = batch["xy"] + torch.tensor([0.05, 0.0])
    assert terms.loss_translation_xy(out, batch).mean().item() == pytest.approx(0.01, rel=1e-4)
    out = gt_output(batch)
    out["seg_logits"] = -out["seg_logits"]
    assert terms.loss_seg(out, batch).mean().item() > 0.9


def test_depth_loss_is_scale_invariant_and_grows_with_noise(batch) -> None:
    out = gt_output(batch)
    out["depth"] = out["depth"] * 1.7  # the paper's λ = 1: a global scale costs nothing
    assert terms.loss_depth(out, batch).mean().item() == pytest.approx(0.0, abs=1e-5)
    out["depth"] = out["depth"] * (1 + 0.2 * torch.rand_like(out["depth"]))
    assert terms.loss_depth(out, batch).mean().item() > 1e-3
    assert terms.loss_depth(out, batch, si_lambda=0.5).mean().item() > terms.loss_depth(out, batch).mean().item()


def test_projection_hull_minimum_and_perturbation(batch) -> None:
    out = gt_output(batch)
    with torch.no_grad():
        uv = terms.predicted_points_px(out, batch, 256).double().numpy()
    hull = torch.stack([torch.from_numpy(terms.hull_mask(u, S)) for u in uv])[:, None].float()
    out["seg_logits"] = (hull * 2 - 1) * 50.0
    at_min = terms.loss_projection(out, batch).mean().item()
    assert at_min == pytest.approx(0.0, abs=1e-4)
    moved = dict(out, xy=out["xy"] + 0.15)
    assert terms.loss_projection(moved, batch).mean().item() > at_min + 0.1
    # Both hulls of the ground-truth pose match the ground-truth mask of this (convex) box model closely,
    # and the concave hull never covers more than the convex one.
    for kind in ("concave", "convex"):
        assert terms.loss_projection(gt_output(batch), batch, hull=kind).mean().item() < 0.15
    for u in uv:
        assert terms.hull_mask(u, S, "concave").sum() <= terms.hull_mask(u, S, "convex").sum()


def test_projection_soft_prefers_the_ground_truth_pose(batch) -> None:
    out = gt_output(batch)
    at_gt = terms.loss_projection_soft(out, batch).mean().item()
    turned = torch.from_numpy(rot_z(60)).float() @ out["R"]
    for perturbed in (dict(out, xy=out["xy"] + 0.1), dict(out, R=turned), dict(out, z=out["z"] * 1.4)):
        assert terms.loss_projection_soft(perturbed, batch).mean().item() > at_gt


def _head_grads(model: PICO) -> dict[str, torch.Tensor | None]:
    p = model.pose
    return {
        "rot": p.rot_head.weight.grad,
        "xy": p.xy_head.weight.grad,
        "z": p.z_head.weight.grad,
        "seg": model.seg_head.weight.grad,
    }


def _nonzero(g: torch.Tensor | None) -> bool:
    return g is not None and bool(g.abs().sum() > 0)


def test_soft_projection_reaches_the_pose_heads_and_hull_does_not(batch) -> None:
    torch.manual_seed(0)
    model = PICO("resnet18").train()
    terms.loss_projection_soft(model(batch["image"]), batch).mean().backward()
    g = _head_grads(model)
    assert _nonzero(g["rot"]) and _nonzero(g["xy"]) and _nonzero(g["z"]) and _nonzero(g["seg"])
    model.zero_grad(set_to_none=True)
    terms.loss_projection(model(batch["image"]), batch).mean().backward()
    g = _head_grads(model)
    assert not _nonzero(g["rot"]) and not _nonzero(g["xy"]) and not _nonzero(g["z"])
    assert _nonzero(g["seg"])


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_finite_gradient_at_identity_rotation_and_empty_mask(batch, name) -> None:
    out = gt_output(batch)  # perfect R: geodesic at exactly 0
    leaves = {k: v.detach().clone().requires_grad_(True) for k, v in out.items()}
    leaves["seg_logits"] = torch.full_like(out["seg_logits"], -1e4).requires_grad_(True)  # empty predicted mask
    leaves["depth"] = torch.zeros_like(out["depth"]).requires_grad_(True)  # ReLU-dead depth head
    REGISTRY[name](leaves, batch).mean().backward()
    for k, v in leaves.items():
        assert v.grad is None or torch.isfinite(v.grad).all(), (name, k)


def test_presets_reproduce_table_2_rows() -> None:
    assert set(PRESETS["rt"]) == {"rotation", "translation_xy", "translation_z"}
    assert set(PRESETS["full"]) == {
        "seg",
        "depth",
        "projection",
        "points",
        "rotation",
        "translation_xy",
        "translation_z",
    }
    assert "projection_soft" in PRESETS["full-soft"] and "projection" not in PRESETS["full-soft"]
    assert tuple(PRESETS) == get_args(LossPreset)  # the Literal of loss.preset names exactly the presets
    assert not LossConfig(preset="rt").needs_decoder and LossConfig(preset="rt+seg").needs_decoder
    with pytest.raises(ValueError, match="unknown loss term"):
        LossConfig(weights={"sge": 1.0})
    with pytest.raises(ValueError, match=r"preset: 'all' is not one of \['rt', "):
        LossConfig(preset="all")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="projection_hull: 'round' is not one of"):
        LossConfig(projection_hull="round")  # type: ignore[arg-type]


def test_weights_override_the_preset() -> None:
    """loss.weights are per-term overrides of the preset's weights; the loss uses the resolved weights."""
    cfg = LossConfig(preset="rt", weights={"seg": 2.0, "translation_z": 0.0})
    assert cfg.resolved_weights == {"rotation": 1.0, "translation_xy": 1.0, "translation_z": 0.0, "seg": 2.0}
    assert cfg.active == {"rotation": 1.0, "translation_xy": 1.0, "seg": 2.0} and cfg.needs_decoder
    assert LossConfig().resolved_weights == PRESETS["full"]


def test_the_config_names_exactly_the_terms_the_registry_computes() -> None:
    """`TERMS` (the torch-free config's list, which validates ``loss.weights``) and `REGISTRY` agree; a term's
    options from the config are bound to its function."""
    assert tuple(REGISTRY) == TERMS and DECODER_TERMS <= set(TERMS)
    with pytest.raises(ValueError, match=r"unknown loss term\(s\) \['segg'\]"):
        LossConfig(weights={"segg": 1.0})
    term = loss_term(LossConfig(depth_si_lambda=0.25), "depth")
    assert term.func is terms.loss_depth and term.keywords == {"si_lambda": 0.25}
    assert loss_term(LossConfig(), "rotation").keywords == {}


def test_compute_losses_returns_total_and_terms_and_rejects_nan(batch) -> None:
    cfg = LossConfig(preset="full", weights={"seg": 2.0})
    out = gt_output(batch)
    out["R"] = torch.from_numpy(rot_z(30.0)).float() @ out["R"]
    total, values = compute_losses(out, batch, cfg)
    assert set(values) == set(PRESETS["full"])
    assert total.item() == pytest.approx(sum(cfg.resolved_weights[k] * v.item() for k, v in values.items()), rel=1e-6)
    out["z"] = out["z"] * float("nan")
    with pytest.raises(NonFiniteLossError, match="translation_z"):
        compute_losses(out, batch, cfg)


def test_initial_terms_are_balanced(batch) -> None:
    """Units are chosen so that no term dominates an untrained network's total (docs/design/losses.md)."""
    torch.manual_seed(0)
    model = PICO("resnet18").train()
    _, values = compute_losses(model(batch["image"]), batch, LossConfig(preset="full"))
    v = {k: x.item() for k, x in values.items()}
    assert max(v.values()) < 0.6 * sum(v.values()), v
    assert all(0.001 < x < 5 for x in v.values()), v


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["full", "full-soft"])
def test_overfits_a_batch(batch, preset) -> None:
    torch.manual_seed(0)
    model = PICO("resnet18").train()
    cfg = LossConfig(preset=preset)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    history = []
    for _ in range(40):
        total, _ = compute_losses(model(batch["image"]), batch, cfg)
        opt.zero_grad()
        total.backward()
        opt.step()
        history.append(total.item())
    assert min(history[-5:]) < 0.5 * history[0], history
