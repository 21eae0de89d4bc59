"""symmetrynet.train: steps, the run's summary, log and resume, lr schedule, validation errors."""

from __future__ import annotations

import copy
import dataclasses
import math
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from symmetrynet.config import TrainConfig
from symmetrynet.engine.checkpoint import load_checkpoint
from symmetrynet.geometry import Reflection, Rotation
from symmetrynet.model import ModelConfig, SymmetryNet
from symmetrynet.predictor import CHECKPOINT_KIND
from symmetrynet.targets import symmetry_centre
from symmetrynet.train import _brief, gt_symmetries, point_errors, train, train_step
from ycb_tools.dataset import PoseDataset, SampleConfig
from ycb_tools.reader import YCBVideo

SMALL = ModelConfig(color_channels=16, global_dim=64, embed_dim=8)


def test_training_steps_lower_the_loss(symnet_batch, symnet_config, tmp_path: Path):
    cfg = symnet_config(tmp_path / "unused")
    torch.manual_seed(0)
    model = SymmetryNet(SMALL)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    first = train_step(model, optimizer, symnet_batch, cfg)["total"]
    for _ in range(15):
        last = train_step(model, optimizer, symnet_batch, cfg)["total"]
    assert last < 0.7 * first


def test_train_returns_the_validation_summary_of_its_objects(each_symnet_run):
    run = each_symnet_run
    summary, cfg = run.summary, run.cfg
    assert {"score", "objects"} <= set(summary) and summary["objects"] > 0
    val = PoseDataset([(cfg.data, cfg.val_list)], SampleConfig(num_points=96), augment=False)
    assert summary["objects"] == min(cfg.max_val_samples, len(val))
    assert 0.0 <= summary["score"] <= 1.0


def test_train_logs_one_finite_record_for_its_epoch(each_symnet_run, read_log):
    log = read_log(each_symnet_run.folder)
    assert len(log) == 1 and np.isfinite(log[0]["train"]["total"])
    assert log[0]["epoch"] == 0


def test_a_resumed_run_goes_on_with_the_next_epoch(each_symnet_run, tmp_path: Path, read_log):
    moved = tmp_path / "run"  # a copy: the session's run stays as it was
    shutil.copytree(each_symnet_run.folder, moved)
    cfg = copy.deepcopy(each_symnet_run.cfg)
    cfg.out, cfg.epochs = str(moved), 2
    train(cfg, resume=True)
    assert [r["epoch"] for r in read_log(moved)] == [0, 1]
    assert load_checkpoint(moved / "last.pt", CHECKPOINT_KIND)["position"]["epoch"] == 2


def test_the_lr_steps_by_gamma_every_lr_step_epochs(bf16_symnet_run: Path):
    state = load_checkpoint(bf16_symnet_run / "last.pt", CHECKPOINT_KIND)
    assert state["optimizer"]["param_groups"][0]["lr"] == pytest.approx(0.25e-3)  # 1e-3 / 2 / 2


def test_brief_keeps_the_numbers_of_a_summary_without_the_curves():
    summary = {"reflection": {"best_f1": 0.5, "curve": [[0.1, 0.2]]}, "score": 0.5, "objects": 3}
    brief = _brief(summary)
    assert brief == {"reflection": {"best_f1": 0.5}, "score": 0.5, "objects": 3}


def test_gt_symmetries_are_the_valid_slots_typed():
    batch = SimpleNamespace(
        ref_point=torch.tensor([[[0.0, 0.0, 0.8], [9.0, 9.0, 9.0], [0.1, 0.0, 0.8]]]),
        ref_normal=torch.tensor([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]]),
        ref_valid=torch.tensor([[True, False, True]]),
        rot_point=torch.tensor([[[0.0, 0.1, 0.8]]]),
        rot_axis=torch.tensor([[[0.0, 0.0, 1.0]]]),
        rot_order=torch.tensor([[4]]),
        rot_valid=torch.tensor([[True]]),
    )
    found = gt_symmetries(batch, 0)
    assert [type(s) for s in found] == [Reflection, Reflection, Rotation]
    np.testing.assert_allclose(found[0].normal, [1.0, 0.0, 0.0])
    np.testing.assert_allclose(found[1].point, [0.1, 0.0, 0.8], atol=1e-7)
    np.testing.assert_allclose(found[1].normal, [0.0, 0.0, 1.0])
    np.testing.assert_allclose(found[2].axis, [0.0, 0.0, 1.0])
    assert found[2].order == 4


def test_point_errors_of_the_gt_itself_are_zero(symnet_batch):
    batch = symnet_batch
    with torch.no_grad():
        pred = SymmetryNet(SMALL).eval()(batch.img, batch.points, batch.choose, matches=False)
    b, n = batch.points.shape[:2]
    assert pred.ref_normal.shape[2] == batch.ref_normal.shape[1]  # a slot per GT plane
    centre = symmetry_centre(
        batch.ref_point, batch.ref_normal, batch.ref_valid, batch.rot_point, batch.rot_axis,
        batch.rot_valid, batch.t,
    )  # fmt: skip
    perfect = dataclasses.replace(
        pred,
        centre=centre[:, None] - batch.points,
        ref_normal=F.normalize(batch.ref_normal, dim=-1)[:, None].expand(b, n, -1, -1),
        rot_axis=F.normalize(batch.rot_axis, dim=-1)[:, None].expand(b, n, -1, -1),
    )
    errors = point_errors(batch, perfect)
    with_symmetry = batch.ref_valid.any(1) | batch.rot_valid.any(1)
    assert len(errors["centre_mm"]) == int(with_symmetry.sum())
    assert len(errors["ref_angle_deg"]) == int(batch.ref_valid.sum())
    assert len(errors["rot_angle_deg"]) == int(batch.rot_valid.sum())
    assert len(errors["ref_angle_deg"]) + len(errors["rot_angle_deg"]) > 0
    for name, values in errors.items():
        assert max(values, default=0.0) < (0.01 if name == "centre_mm" else 0.05), name
        assert all(math.isfinite(v) for v in values), name


def test_roll_augmentation_turns_cloud_pose_and_symmetries_together(symnet_data: Path):
    """The training samples' roll (``TrainConfig.roll_deg``, drawn by the dataset)."""
    root = symnet_data
    plain = SampleConfig(num_points=96, color_jitter=False, translation_noise=0.0)
    rolled = SampleConfig(num_points=96, color_jitter=False, translation_noise=0.0, roll_deg=180)
    lists = [(root, root / "image_sets" / "train.txt")]
    a = PoseDataset(lists, plain, augment=True)
    b = PoseDataset(lists, rolled, augment=True)
    a.set_epoch(0, seed=3)
    b.set_epoch(0, seed=3)
    sa, sb = a[1], b[1]
    turn = sb["R"].double() @ sa["R"].double().T  # the roll
    torch.testing.assert_close(turn[2], torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64),
                               atol=1e-5, rtol=0)  # fmt: skip
    torch.testing.assert_close(sb["points"].double(), sa["points"].double() @ turn.T,
                               atol=1e-5, rtol=0)  # fmt: skip
    torch.testing.assert_close(sb["target"].double(), sa["target"].double() @ turn.T,
                               atol=1e-5, rtol=0)  # fmt: skip
    valid = sa["ref_valid"]
    normals = sa["ref_normal"][valid].double() @ turn.T
    torch.testing.assert_close(sb["ref_normal"][valid].double(), normals, atol=1e-5, rtol=0)
    assert turn[0, 0] < 1 - 1e-6  # it did turn
    assert torch.equal(sa["choose"], sb["choose"])  # every point keeps its pixel


# ------------------------------------------------------------------ objects of many planes


@pytest.fixture(scope="module")
def shape_data(render_dataset, tmp_path_factory) -> Path:
    """4 rendered frames of 3 procedural shapes (a solid of revolution, a prism of 4 to 7
    planes, a box) with the root's own symmetry table."""
    from ycb_tools.shapes import make_shapes, write_shapes

    shapes = make_shapes(3, seed=2)
    tmp = tmp_path_factory.mktemp("shape_data")
    root = render_dataset(tmp / "data", (), 4, 5, meshes={s.name: s.mesh for s in shapes},
                          objects=(2, 3))  # fmt: skip
    table = write_shapes(tmp / "set", shapes, "test")
    shutil.copy(table, root / "symmetries.json")
    return root


def test_training_takes_as_many_plane_slots_as_the_objects_need(shape_data, tmp_path):
    """The prism has more planes than the default 3 slots: with ``--reflection-slots 8`` a
    run trains and saves an 8-slot network; with the default the sample is refused by name."""
    from ycb_tools import registry

    planes = max(YCBVideo(shape_data).symmetries(c).num_reflections for c in (1, 2, 3))
    assert planes > registry.MAX_REFLECTIONS
    slots8 = dataclasses.replace(SMALL, num_reflections=8)
    cfg = TrainConfig(data=str(shape_data), train_list=str(shape_data / "image_sets/train.txt"),
                      val_list="", out=str(tmp_path / "run"), epochs=1, batch_size=2,
                      device="cpu", model=slots8)  # fmt: skip
    cfg.predict.num_points = 64
    train(copy.deepcopy(cfg))
    saved = load_checkpoint(tmp_path / "run" / "last.pt", CHECKPOINT_KIND)
    assert saved["config"]["model"]["num_reflections"] == 8
    cfg3 = dataclasses.replace(cfg, out=str(tmp_path / "run3"), model=SMALL)
    with pytest.raises(ValueError, match="reflections and .* rotations; slots are 3/1"):
        train(copy.deepcopy(cfg3))
    # with skip_over_slots the same 3-slot run trains on the shapes that fit
    skip = dataclasses.replace(cfg3, out=str(tmp_path / "run3s"), skip_over_slots=True)
    train(copy.deepcopy(skip))
    saved = load_checkpoint(tmp_path / "run3s" / "last.pt", CHECKPOINT_KIND)
    assert saved["config"]["skip_over_slots"] is True
    assert saved["config"]["model"]["num_reflections"] == 3


def test_a_run_mixes_roots_each_with_its_own_symmetries(symnet_data, shape_data, tmp_path):
    """``extra_data``: the procedural shapes' root beside the YCB-Video renders. The training
    set holds both roots' objects (as many as the two alone), each sample carries its own
    root's symmetries (the prism's planes from the shapes' table, the can's axis from the
    registry), validation comes only from the roots with a val list, and an 8-slot run
    trains on the mix."""
    from symmetrynet.engine.options import ExtraData, data_sources
    from ycb_tools.dataset import make_datasets

    cfg = TrainConfig(
        data=str(symnet_data), train_list=str(symnet_data / "image_sets/train.txt"),
        val_list=str(symnet_data / "image_sets/test.txt"), out=str(tmp_path / "mix"),
        extra_data=[ExtraData(str(shape_data), str(shape_data / "image_sets/train.txt"))],
        epochs=1, batch_size=2, max_val_samples=4, device="cpu",
        model=dataclasses.replace(SMALL, num_reflections=8),
    )  # fmt: skip
    cfg.predict.num_points = 64
    sample = SampleConfig(num_points=64, max_reflections=8)
    train_set, val_set = make_datasets(data_sources(cfg), sample)
    alone = [
        PoseDataset([(root, root / "image_sets/train.txt")], sample)
        for root in (symnet_data, shape_data)
    ]
    assert len(train_set) == len(alone[0]) + len(alone[1])
    planes = {(s["class_id"].item(), s["frame"]): s["ref_valid"].sum().item() for s in train_set}
    shapes = YCBVideo(shape_data)
    assert max(planes.values()) == max(shapes.symmetries(c).num_reflections for c in (2, 3))
    assert max(planes.values()) > 3  # no YCB-Video object has more than 3
    assert [s.root for s in val_set.sources] == [symnet_data]
    summary = train(copy.deepcopy(cfg))
    assert summary["objects"] == 4
    saved = load_checkpoint(tmp_path / "mix" / "last.pt", CHECKPOINT_KIND)
    assert saved["config"]["extra_data"][0]["root"] == str(shape_data)


def test_init_starts_a_run_from_a_checkpoints_network(symnet_run, symnet_config, tmp_path):
    """``init_checkpoint``: a new run starts from the network of ``symnet_run`` (with an lr
    too small to move it, its parameters stay those weights); other network settings are
    refused by name."""
    from symmetrynet.train import load_init

    start = load_checkpoint(symnet_run.folder / "last.pt", CHECKPOINT_KIND)["model"]
    init = str(symnet_run.folder / "last.pt")
    cfg = dataclasses.replace(symnet_config(tmp_path / "ft", init_checkpoint=init), lr=1e-30)
    train(copy.deepcopy(cfg))
    after = load_checkpoint(tmp_path / "ft" / "last.pt", CHECKPOINT_KIND)["model"]
    net = SymmetryNet(SMALL)
    names = [n for n, _ in net.named_parameters()]
    assert all(torch.allclose(after[n], start[n], atol=1e-12) for n in names)
    fresh = dataclasses.replace(symnet_config(tmp_path / "fresh"), lr=1e-30)
    train(copy.deepcopy(fresh))
    scratch = load_checkpoint(tmp_path / "fresh" / "last.pt", CHECKPOINT_KIND)["model"]
    assert not all(torch.allclose(scratch[n], start[n]) for n in names)
    other = SymmetryNet(dataclasses.replace(SMALL, num_reflections=5))
    with pytest.raises(ValueError, match="num_reflections \\(3 there, 5 here\\)"):
        load_init(other, symnet_run.folder / "last.pt", other.config)
