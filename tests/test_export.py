"""Export: one decoding for PyTorch and ONNX outputs, the graph at parity with PyTorch on real frames (tensors and
final poses), INT8's accuracy change, model.json, and the MLflow side (best run of an experiment, sweep children
included; the ONNX flavour, the registered model and its alias) against a real local `mlflow server`."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from realtime import one_thread, random_checkpoint

from pico_dist.cli import main
from pico_dist.export.onnx_graph import export_pose
from pico_dist.export.parity import PARITY_TOLERANCE, check_parity
from pico_dist.export.pipeline import ExportOptions, eval_dataset, export_run
from pico_dist.export.quantize import INT8_BOUND, bound_exceeded
from pico_dist.export.runs import best_run
from pico_dist.geometry.pose_encoding import predicted_pose
from pico_dist.geometry.so3 import is_rotation_array
from pico_dist.infer.session import ort_session, run_pose
from pico_dist.infer.spec import read_spec
from pico_dist.models import PICO
from pico_dist.train.model_state import load_trained_model


@pytest.mark.parametrize("rotation", ["9d", "6d"])
def test_the_raw_rotation_values_decode_to_the_networks_pose(rotation: str) -> None:
    torch.manual_seed(0)
    model = PICO("resnet18", rotation=rotation).eval()
    with torch.no_grad():
        out = model.forward_pose(torch.randn(3, 3, 64, 64))
    crop = {
        "K_full": torch.tensor([[800.0, 0, 480], [0, 800, 270], [0, 0, 1]]).expand(3, 3, 3),
        "box": torch.tensor([[400.0, 200, 560, 360]]).expand(3, 4),
        "z_to_mm": torch.full((3,), 2.5),
        "R_crop": torch.eye(3).expand(3, 3, 3),
    }
    from_R = predicted_pose(out, crop)
    from_raw = predicted_pose({k: out[k] for k in ("rot_raw", "xy", "z")}, crop)  # what the 9d graph gives
    assert torch.allclose(from_R, from_raw, atol=1e-6)
    assert is_rotation_array(from_raw[:, :, :3].double().numpy()).all()


def test_the_graph_is_at_parity_with_pytorch_on_real_frames(exported_model) -> None:
    d = exported_model.model_dir
    parity = json.loads((d / "parity.json").read_text())
    assert parity["passed"] and parity["frames"] == 4 and parity["tolerance"] == PARITY_TOLERANCE
    assert parity["poses"]["rotation_deg_max"] < 0.01 and parity["poses"]["translation_mm_max"] < 0.01
    assert not (d / "pose.onnx.data").exists()  # one self-contained file
    spec = read_spec(d)
    assert spec == exported_model.spec and spec.output_names == ("rot_raw", "xy", "z")
    assert (spec.square, spec.scale_invariant_z, spec.allocentric, spec.image_size) == (True, True, True, 64)
    assert np.allclose(spec.K_array[0, 0], 818.0454)
    session = ort_session(d / "pose.onnx")
    for batch in (1, 5):  # the batch axis is dynamic
        out = run_pose(session, np.zeros((batch, 3, 64, 64), np.float32))
        assert out["rot_raw"].shape == (batch, 9) and out["xy"].shape == (batch, 2) and out["z"].shape == (batch,)


@pytest.mark.slow
def test_the_6d_head_exports_its_rotation_in_the_graph(synth_root, tmp_path) -> None:
    model, cfg, _ = load_trained_model(random_checkpoint(synth_root, tmp_path / "best.pt", rotation="6d"))
    session = ort_session(export_pose(model, tmp_path / "pose.onnx", cfg.data.image_size))
    assert [o.name for o in session.get_outputs()] == ["R", "xy", "z"]
    report = check_parity(model, session, eval_dataset(cfg, str(synth_root), "TEST"))
    assert not report.failures, report.failures


def test_int8_accuracy_change_is_measured_on_test(exported_model) -> None:
    q = exported_model.int8
    d = exported_model.model_dir
    assert (d / "pose_int8.onnx").stat().st_size < 0.5 * (d / "pose.onnx").stat().st_size  # int8 weights
    assert json.loads((d / "int8.json").read_text())["delta"] == q.delta
    assert q.split == "TEST" and q.frames == 4 and set(q.bound) == set(INT8_BOUND)
    for k, v in q.delta.items():
        assert np.isfinite(v) and v == pytest.approx(q.int8[k] - q.fp32[k]), k
    # The INT8 graph gives nearly the fp32 graph's poses (a random-init network, so no accuracy to speak of).
    assert q.pose_difference["rotation_deg_median"] < 5.0 and q.pose_difference["translation_mm_median"] < 5.0
    assert bound_exceeded({"rot_error_deg": 1.5, "trans_error_mm": 0.1, "add_10": -0.05}) == [
        "rot_error_deg changed by +1.500 (bound +1.000)",
        "add_10 changed by -0.050 (bound -0.020)",
    ]


@pytest.fixture
def tracking(shared_mlflow) -> str:
    """A real MLflow server on PostgreSQL (its model registry included), the store of docker/ and k8s/, shared by
    the session's tests."""
    return shared_mlflow.uri


def _logged_run(client, exp_id: str, loss: float, checkpoint=None, parent: str | None = None) -> str:
    tags = {"mlflow.parentRunId": parent} if parent else {}
    if checkpoint is not None:
        tags["best_checkpoint"] = str(checkpoint)
    run = client.create_run(exp_id, tags=tags)
    client.log_metric(run.info.run_id, "val/loss", loss)
    client.set_terminated(run.info.run_id)
    return run.info.run_id


@pytest.mark.slow
def test_the_best_sweep_child_is_exported_logged_and_registered(
    synth_root, random_checkpoint, trained_detector, tracking, mlflow_experiment, tmp_path
) -> None:
    from mlflow import MlflowClient

    client = MlflowClient(tracking)
    exp = client.create_experiment(mlflow_experiment)
    parent = _logged_run(client, exp, 0.9)
    best = _logged_run(client, exp, 0.3, random_checkpoint, parent)
    _logged_run(client, exp, 0.5, random_checkpoint, parent)
    _logged_run(client, exp, 0.1)  # better, but no checkpoint: passed over
    chosen = best_run(tracking, mlflow_experiment, "val/loss", "min")
    assert (chosen.run_id, chosen.value) == (best, 0.3)
    opts = ExportOptions(
        detector=str(trained_detector.path), int8=True, parity_frames=2, calibration_frames=4, threads=1
    )
    with one_thread():
        report = export_run(tracking, chosen, tmp_path / "export", opts)
    assert read_spec(report.model_dir).run_id == best
    for name in ("pico-LND", "pico-LND-int8"):
        version = client.get_model_version_by_alias(name, "champion")
        assert version.run_id == best and version.version == report.registered[name]
    run = client.get_run(best)
    assert {"export/int8_delta/rot_error_deg", "export/parity/rotation_deg_max"} <= set(run.data.metrics)
    listed = {f.path for f in client.list_artifacts(best, "export")}
    assert {"export/detector.onnx", "export/model.json", "export/int8.json", "export/parity.json"} <= listed
    import mlflow.onnx

    mlflow.set_tracking_uri(tracking)
    (tmp_path / "registered").mkdir()
    onnx_model = mlflow.onnx.load_model("models:/pico-LND@champion", dst_path=str(tmp_path / "registered"))
    assert [o.name for o in onnx_model.graph.output] == ["rot_raw", "xy", "z"]


def test_export_errors_are_one_line(tmp_path, capsys) -> None:
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    assert main(["export", "--experiment", "nothing-here", "--tracking-uri", uri]) == 3  # no store: none is made
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: tracking URI {uri} (--tracking-uri): no MLflow store there")
    assert not (tmp_path / "mlflow.db").exists()
    from mlflow import MlflowClient

    MlflowClient(uri).search_experiments()  # an empty store
    assert main(["export", "--experiment", "nothing-here", "--tracking-uri", uri]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]  # after MLflow's own log lines creating the database
    assert err.startswith("error: experiment 'nothing-here' does not exist at sqlite:") and err.endswith(
        "(found: Default)"
    )
    assert main(["export", "--checkpoint", str(tmp_path / "missing.pt")]) == 1
    assert capsys.readouterr().err.strip() == f"error: {tmp_path / 'missing.pt'}: checkpoint does not exist"
