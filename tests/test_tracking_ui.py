"""MLflow as the place where runs are compared: run names, tags, dataset inputs and their digests, the printed links,
system metrics and the validation pose images. The end-to-end test trains against a real `mlflow server` and reads
everything back through MlflowClient; nothing is mocked."""

from __future__ import annotations

import shutil
from urllib.parse import parse_qs, urlsplit

import cv2
import numpy as np
import pytest
from helpers import ROOT, run, smoke_command, write_organisers_layout

from pico_dist.data.digest import split_digest
from pico_dist.data.surgripe import SurgRIPESplit
from pico_dist.reports.pose_grid import AXIS_COLOURS, draw_pose_axes, pose_grid, project_axes
from pico_dist.sweep.trial import TrialSpec, trial_overrides
from pico_dist.tracking.datasets import dataset_input
from pico_dist.tracking.facts import system_metrics_choice
from pico_dist.tracking.outbox import Outbox, is_duplicate_key, is_permanent
from pico_dist.tracking.run_names import sweep_run_name
from pico_dist.tracking.ui import EXPERIMENT_KIND_TAG, ML_EXPERIMENT_KIND, browse_lines, run_url, runs_table_url
from pico_dist.train.config import load_config
from pico_dist.train.loop import default_run_name
from pico_dist.train.val_images import POSE_IMAGES_KEY, pose_images_due

SMOKE = ROOT / "configs" / "smoke.yaml"


@pytest.fixture
def server(shared_mlflow) -> str:
    """The session's real MLflow server on PostgreSQL (each test here logs to experiments of its own)."""
    return shared_mlflow.uri


# --------------------------------------------------------------------------------------------- names


def test_a_run_is_named_by_preset_tool_encoder_and_seed() -> None:
    assert default_run_name(load_config(SMOKE)) == "full-LND-resnet18-s0"
    cfg = load_config(SMOKE, ["loss.preset=rt+seg", "data.tool=MBF", "model.encoder=resnet34", "train.seed=2"])
    assert default_run_name(cfg) == "rt+seg-MBF-resnet34-s2"
    assert default_run_name(load_config(SMOKE, ["tracking.run_name=mine"])) == "mine"


def test_a_sweeps_parent_is_named_after_the_sweep_and_its_grid() -> None:
    pytest.importorskip("ray")
    from pico_dist.sweep.space import ablation_space, describe_space, loss_weight_space

    grid = describe_space(ablation_space(["rt", "full"], ["LND", "MBF"], [0, 1, 2]))
    assert sweep_run_name("ablation", grid) == "ablation [preset=rt,full × tool=LND,MBF × seed=0,1,2]"
    weights = loss_weight_space(0.1, 10.0)
    assert describe_space(weights) == "preset=full × 7 loss.weights.* ~ loguniform(0.1, 10)"
    assert len(sweep_run_name("x" * 300, grid)) == 250


def test_grid_trials_keep_the_default_name_and_search_trials_name_their_weights(tmp_path) -> None:
    spec = TrialSpec(config=str(SMOKE), tracking_uri="http://127.0.0.1:1", sweep_id="s-1", parent_run_id="p")
    grid = trial_overrides(spec, {"loss.preset": "rt", "data.tool": "LND", "train.seed": 1}, tmp_path, "t1")
    assert not any(o.startswith("tracking.run_name=") for o in grid)
    cfg = load_config(SMOKE, grid)
    assert default_run_name(cfg) == "rt-LND-resnet18-s1" and cfg.tracking.tags["sweep_id"] == "s-1"
    search = trial_overrides(spec, {"loss.preset": "full", "loss.weights.seg": 0.5}, tmp_path, "t2")
    assert default_run_name(load_config(SMOKE, search)) == "w:seg=0.5"


# --------------------------------------------------------------------------------------------- data digest


def test_the_digest_tells_data_apart_and_changes_when_a_pose_changes(tmp_path) -> None:
    root = write_organisers_layout(tmp_path / "a", splits=("TRAIN",), n=3)
    digest = split_digest(SurgRIPESplit(root, "LND", "TRAIN"))
    assert len(digest) == 10 and digest == split_digest(SurgRIPESplit(root, "LND", "TRAIN"))
    copy = tmp_path / "b"
    shutil.copytree(root, copy)
    assert split_digest(SurgRIPESplit(copy, "LND", "TRAIN")) == digest  # where the data lies does not matter
    assert split_digest(SurgRIPESplit(copy, "LND", "TRAIN"), n_frames=2) != digest  # data.max_frames
    pose_file = copy / "LND" / "TRAIN" / "pose" / "1.npy"
    pose = np.load(pose_file)
    pose[0, 3] += 1e-3  # one pose moves by a micrometre
    np.save(pose_file, pose)
    assert split_digest(SurgRIPESplit(copy, "LND", "TRAIN")) != digest
    np.save(pose_file, pose.astype(np.float32).astype(np.float64))
    moved = split_digest(SurgRIPESplit(copy, "LND", "TRAIN"))
    np.save(pose_file, pose.astype(np.float32))  # the same values in another dtype
    assert split_digest(SurgRIPESplit(copy, "LND", "TRAIN")) == moved


# --------------------------------------------------------------------------------------------- links


def test_links_open_the_run_and_the_runs_table_of_a_machine_learning_experiment() -> None:
    assert (
        run_url("http://h:5000/", "3", "abc") == "http://h:5000/#/experiments/3/runs/abc?workflowType=machine_learning"
    )
    table = runs_table_url("http://h:5000", "3", 'tags.sweep_id = "s-1"')
    fragment = urlsplit(urlsplit(table).fragment)
    assert fragment.path == "/experiments/3/runs"
    assert parse_qs(fragment.query) == {"workflowType": ["machine_learning"], "searchFilter": ['tags.sweep_id = "s-1"']}
    server = browse_lines("https://mlflow.example.org", "3", "abc")
    assert server == [
        "MLflow run: https://mlflow.example.org/#/experiments/3/runs/abc?workflowType=machine_learning",
        "runs table: https://mlflow.example.org/#/experiments/3/runs?workflowType=machine_learning",
    ]
    local = browse_lines("sqlite:////data/my runs/mlflow.db", "3", "abc", artifacts_destination="/data/art")
    assert local[0] == (
        "browse with: mlflow ui --backend-store-uri 'sqlite:////data/my runs/mlflow.db' "
        "--artifacts-destination /data/art  (then open)"
    )
    assert local[1] == "MLflow run: http://127.0.0.1:5000/#/experiments/3/runs/abc?workflowType=machine_learning"


def test_system_metrics_are_on_by_default_on_gpus_when_mlflow_can_log_them() -> None:
    assert system_metrics_choice(None, cuda=True, have_psutil=True, have_pynvml=True) == (True, None)
    assert system_metrics_choice(None, cuda=False, have_psutil=True, have_pynvml=True) == (None, None)  # MLflow's env
    assert system_metrics_choice(False, cuda=True, have_psutil=True, have_pynvml=True) == (False, None)
    assert system_metrics_choice(True, cuda=False, have_psutil=True, have_pynvml=False) == (True, None)
    on, warning = system_metrics_choice(None, cuda=True, have_psutil=True, have_pynvml=False)
    assert on and "nvidia-ml-py" in warning
    off, warning = system_metrics_choice(True, cuda=True, have_psutil=False, have_pynvml=True)
    assert off is False and "psutil" in warning


# --------------------------------------------------------------------------------------------- pose images


def _front_pose(R: np.ndarray | None = None, z: float = 100.0) -> np.ndarray:
    return np.concatenate([np.eye(3) if R is None else R, [[0.0], [0.0], [z]]], axis=1)


K64 = np.array([[100.0, 0, 32], [0, 100.0, 32], [0, 0, 1]])


def test_axes_are_drawn_where_the_pose_projects_them() -> None:
    uv = project_axes(_front_pose(), K64, 20.0)
    np.testing.assert_allclose(uv, [[32, 32], [52, 32], [32, 52], [32, 32]])  # z points away from the camera
    black = np.zeros((64, 64, 3), np.uint8)
    drawn = draw_pose_axes(black, _front_pose(), K64, 20.0, thickness=1)
    assert drawn is not black and not black.any()  # a copy; the input is untouched
    for pixel, colour in ((drawn[32, 45], AXIS_COLOURS[0]), (drawn[45, 32], AXIS_COLOURS[1])):  # x right, y down
        assert np.abs(pixel.astype(int) - colour).max() < 40  # (anti-aliased)
    assert not drawn[5:20, 5:20].any()  # nothing far from the axes
    assert not draw_pose_axes(black, _front_pose(z=-50.0), K64, 20.0).any()  # behind the camera: nothing


def test_the_grid_holds_a_tile_per_crop_with_both_poses_and_a_legend() -> None:
    images = np.full((5, 64, 64, 3), 128, np.uint8)
    P_gt = np.stack([_front_pose()] * 5)
    rot = cv2.Rodrigues(np.array([0.0, 0.0, np.pi / 2]))[0]
    P_pred = np.stack([_front_pose(rot)] * 5)
    grid = pose_grid(images, P_pred, P_gt, np.stack([K64] * 5), 20.0, cols=3, tile=96)
    assert grid.shape == (2 * 96 + 20, 3 * 96, 3) and grid.dtype == np.uint8
    assert not grid[96:192, 2 * 96 :].any()  # the sixth cell is padding
    first = grid[:96, :96].astype(int)
    assert (np.abs(first - 128).sum(-1) > 60).sum() > 100  # axes and the label were drawn on the grey crop
    with pytest.raises(ValueError, match="5 images, 4 predicted"):
        pose_grid(images, P_pred[:4], P_gt, np.stack([K64] * 5), 20.0)
    assert [e for e in range(10) if pose_images_due(4, e, 10)] == [0, 4, 8, 9]
    assert not any(pose_images_due(0, e, 10) for e in range(10))


# --------------------------------------------------------------------------------------------- end to end


@pytest.mark.slow
def test_a_run_shows_what_it_is_on_a_real_server(synth_root, tmp_path, server, mlflow_experiment) -> None:
    """A smoke run against a real `mlflow server`: its name and tags, the TRAIN and TEST splits as dataset inputs
    with their digests, the links it prints, a pose grid per epoch and system metrics."""
    from mlflow import MlflowClient

    out = tmp_path / "run"
    overrides = [
        "tracking.enabled=true",
        f"tracking.tracking_uri={server}",
        f"tracking.experiment={mlflow_experiment}",
        "tracking.pose_images_every=1",
        "tracking.system_metrics=true",
        "tracking.system_metrics_interval_s=0.5",
        "tracking.log_checkpoint=false",
    ]
    proc = run(smoke_command(synth_root, out, *overrides), tmp_path)
    client = MlflowClient(server)
    exp = client.get_experiment_by_name(mlflow_experiment)
    assert exp.tags[EXPERIMENT_KIND_TAG] == ML_EXPERIMENT_KIND  # the UI opens on the runs table, not GenAI
    (mlrun,) = client.search_runs([exp.experiment_id], 'tags.preset = "full" and tags.encoder = "resnet18"')
    run_id = mlrun.info.run_id
    assert mlrun.info.run_name == "full-LND-resnet18-s0" and mlrun.info.status == "FINISHED"
    train_split = SurgRIPESplit(synth_root, "LND", "TRAIN")
    digest = split_digest(train_split, 16)
    tags = mlrun.data.tags
    assert {k: tags[k] for k in ("preset", "tool", "encoder", "seed", "data_digest")} == {
        "preset": "full",
        "tool": "LND",
        "encoder": "resnet18",
        "seed": "0",
        "data_digest": digest,
    }

    inputs = {d.dataset.name: d for d in client.get_run(run_id).inputs.dataset_inputs}
    assert set(inputs) == {"LND/TRAIN", "LND/TEST"}
    context = {name: {t.key: t.value for t in d.tags}["mlflow.data.context"] for name, d in inputs.items()}
    assert context == {"LND/TRAIN": "training", "LND/TEST": "evaluation"}
    assert inputs["LND/TRAIN"].dataset.digest == digest
    assert inputs["LND/TEST"].dataset.digest == split_digest(SurgRIPESplit(synth_root, "LND", "TEST"))
    assert str(synth_root.resolve()) in inputs["LND/TRAIN"].dataset.source
    changed = tmp_path / "changed"
    shutil.copytree(synth_root / "LND" / "TRAIN", changed / "LND" / "TRAIN")
    pose_file = changed / "LND" / "TRAIN" / "pose" / f"{train_split.names[0]}.npy"
    np.save(pose_file, np.load(pose_file) + np.array([0.0, 0.0, 0.0, 0.01]))  # 10 µm in x, y, z
    assert split_digest(SurgRIPESplit(changed, "LND", "TRAIN"), 16) != digest

    lines = proc.stdout.splitlines()
    assert f"MLflow run: {run_url(server, exp.experiment_id, run_id)}" in lines
    assert f"runs table: {runs_table_url(server, exp.experiment_id)}" in lines

    images = [f.path for f in client.list_artifacts(run_id, "images") if f.path.endswith(".png")]
    key = POSE_IMAGES_KEY.replace("/", "~")  # how MLflow files an image key
    assert sorted(int(p.split("+step+")[1].split("+")[0]) for p in images) == [0, 1] and all(key in p for p in images)
    png = cv2.imread(client.download_artifacts(run_id, images[0], str(tmp_path)))
    assert png.shape == (192 + 20, 4 * 192, 3)  # the 4 validation crops of the smoke run, one row

    cpu = client.get_metric_history(run_id, "system/cpu_utilization_percentage")
    assert cpu and all(0 <= m.value <= 100 for m in cpu)


@pytest.mark.slow
def test_a_sweeps_parent_run_is_named_tagged_and_linked(tmp_path, server) -> None:
    """The parent run a sweep starts (no Ray needed for it): named after the sweep and its grid, tagged with the
    sweep id, in a machine-learning experiment; its links lead to it and to the runs table of that sweep."""
    pytest.importorskip("ray")
    from mlflow import MlflowClient

    from pico_dist.sweep.driver import start_parent_run, sweep_browse_lines
    from pico_dist.sweep.space import ablation_space, describe_space

    name = sweep_run_name("smoke-ablation", describe_space(ablation_space(["rt", "full"], ["LND"], [0])))
    parent = start_parent_run(server, "pico-sweeps-ui", name, None, {"sweep_id": "smoke-ablation-1"})
    got = MlflowClient(server).get_run(parent)
    assert got.info.run_name == "smoke-ablation [preset=rt,full × tool=LND × seed=0]"
    assert got.data.tags["sweep_id"] == "smoke-ablation-1" and got.data.tags["sweep"] == "true"
    exp = MlflowClient(server).get_experiment(got.info.experiment_id)
    assert exp.tags[EXPERIMENT_KIND_TAG] == ML_EXPERIMENT_KIND
    lines = sweep_browse_lines(server, server, parent, "smoke-ablation-1")
    this_sweep = 'tags.sweep_id = "smoke-ablation-1"'
    assert lines == [
        f"MLflow sweep: {run_url(server, exp.experiment_id, parent)}",
        f"runs table: {runs_table_url(server, exp.experiment_id, this_sweep)}",
    ]
    store = f"sqlite:///{tmp_path / 'mlflow.db'}"  # a sweep that served a local store itself
    local = sweep_browse_lines(store, server, parent, "smoke-ablation-1")
    assert local[0].startswith(f"browse with: mlflow ui --backend-store-uri {store} --artifacts-destination ")
    assert local[1] == f"MLflow sweep: {run_url('http://127.0.0.1:5000', exp.experiment_id, parent)}"


def test_a_duplicate_key_answer_is_sent_again_and_a_refusal_is_not() -> None:
    """The stores' three wordings of a duplicate key (sqlite, PostgreSQL, MySQL), answered as a 400, are worth
    sending again; another 400 or 404 is a refusal."""
    from mlflow.exceptions import MlflowException
    from mlflow.protos.databricks_pb2 import INVALID_PARAMETER_VALUE, RESOURCE_DOES_NOT_EXIST

    for text in (
        "UNIQUE constraint failed: datasets.name, datasets.digest",
        'duplicate key value violates unique constraint "dataset_pk"',
        "Duplicate entry 'LND/TRAIN-0123' for key 'PRIMARY'",
    ):
        answer = MlflowException(text, INVALID_PARAMETER_VALUE)
        assert answer.get_http_status_code() == 400
        assert is_duplicate_key(answer) and not is_permanent(answer), text
    for refusal in (
        MlflowException("RESOURCE_DOES_NOT_EXIST: run abc", RESOURCE_DOES_NOT_EXIST),
        MlflowException("Changing param values is not allowed", INVALID_PARAMETER_VALUE),
    ):
        assert not is_duplicate_key(refusal) and is_permanent(refusal), refusal


def test_trials_logging_one_split_at_the_same_moment_all_get_it(server, mlflow_experiment, tmp_path) -> None:
    """Eight runs log the same dataset (name, digest) at once through their outboxes and a real server, as a sweep's
    trials do at start-up: each run ends with the input, none refused or kept back."""
    import threading

    from mlflow import MlflowClient

    client = MlflowClient(server)
    exp = client.create_experiment(mlflow_experiment)
    runs = [client.create_run(exp).info.run_id for _ in range(8)]
    fields, tags = dataset_input("LND/TRAIN", "0123456789", tmp_path / "data", "training")
    boxes = [Outbox(server, run_id, tmp_path / f"outbox-{i}").start() for i, run_id in enumerate(runs)]
    barrier = threading.Barrier(len(boxes))

    def log(box: Outbox) -> None:
        barrier.wait()
        box.log_dataset(fields, tags)

    threads = [threading.Thread(target=log, args=(box,)) for box in boxes]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert [box.close(timeout_s=60) for box in boxes] == [None] * len(boxes)  # nothing kept back
    assert [(box.sent, box.dropped) for box in boxes] == [(1, 0)] * len(boxes)
    for run_id in runs:
        assert [d.dataset.name for d in client.get_run(run_id).inputs.dataset_inputs] == ["LND/TRAIN"]
