"""DenseFusion-sym training, PoseEstimator and ``dfsym`` on a tiny rendered set and the real
sample frames."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from densefusion_sym.build import build_model
from densefusion_sym.cli import main
from densefusion_sym.config import TrainConfig
from densefusion_sym.estimator import PoseEstimator
from densefusion_sym.evaluate import evaluate_poses
from densefusion_sym.train import Schedule, train, train_step
from symmetrynet.config import TrainConfig as SymTrainConfig
from symmetrynet.engine.checkpoint import CheckpointError, save_checkpoint
from symmetrynet.model import ModelConfig, SymmetryNet
from symmetrynet.predictor import CHECKPOINT_KIND as SYMNET_KIND
from ycb_tools.batch import collate
from ycb_tools.dataset import PoseDataset, SampleConfig
from ycb_tools.reader import YCBVideo

SMALL_SYM = ModelConfig(color_channels=16, global_dim=32, embed_dim=4)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, render_dataset):
    """A small rendered dataset, a SymmetryNet checkpoint and one batch."""
    base = tmp_path_factory.mktemp("dfsym")
    names = ("003_cracker_box", "024_bowl", "025_mug", "061_foam_brick")
    root = render_dataset(base / "data", names, 5, 3)
    symnet = SymmetryNet(SMALL_SYM)
    sym_cfg = SymTrainConfig(model=SMALL_SYM)
    ckpt = save_checkpoint(
        base / "symnet.pt", SYMNET_KIND, {"config": sym_cfg.to_dict(), "model": symnet.state_dict()}
    )
    sample = SampleConfig(num_points=64, num_model_points=100, crop_size=64)
    ds = PoseDataset([(root, root / "image_sets" / "train.txt")], sample)
    torch.manual_seed(0)
    batch = next(iter(DataLoader(ds, batch_size=4, shuffle=True, collate_fn=collate)))
    return root, ckpt, batch


def _cfg(root: Path, out: Path, sym: str, ckpt: Path | None = None, **kw) -> TrainConfig:
    values = dict(
        data=str(root), train_list=str(root / "image_sets/train.txt"),
        val_list=str(root / "image_sets/test.txt"), out=str(out), sym=sym,
        symnet_checkpoint=str(ckpt or ""), epochs=1, batch_size=4, lr=1e-3, num_points=64,
        num_model_points=100, crop_size=64, max_val_samples=6, device="cpu",
    )  # fmt: skip
    cfg = TrainConfig(**{**values, **kw})
    cfg.symnet_model = SMALL_SYM
    return cfg


@pytest.mark.parametrize("sym", ["none", "frozen", "joint"])
def test_a_few_steps_of_each_mode_lower_the_loss(tiny, tmp_path: Path, sym: str):
    root, ckpt, batch = tiny
    cfg = _cfg(root, tmp_path, sym, ckpt if sym == "frozen" else None)
    torch.manual_seed(0)
    model = build_model(cfg, "cpu")
    opt = {
        "estimator": torch.optim.Adam(model.estimator_parameters(), lr=1e-3),
        "refiner": torch.optim.Adam(model.refiner.parameters(), lr=1e-3),
    }
    schedule = Schedule(cfg)
    first = train_step(model, opt, batch, cfg, schedule)
    for _ in range(7):
        last = train_step(model, opt, batch, cfg, schedule)
    assert last["pose"] < 0.8 * first["pose"]
    if sym == "joint":
        assert "sym" in first and last["sym"] < first["sym"]
    # the refiner stage trains the refiner alone and lowers its distance
    schedule.refining = True
    before = [p.detach().clone() for p in model.posenet.parameters()]
    first = train_step(model, opt, batch, cfg, schedule)
    for _ in range(7):
        last = train_step(model, opt, batch, cfg, schedule)
    assert last["refine"] < first["refine"]
    assert all(torch.equal(a, b) for a, b in zip(before, model.posenet.parameters(), strict=True))


def test_train_resume_and_predict_on_real_frames(tiny, tmp_path: Path, ycb_sample_root):
    root, ckpt, _ = tiny
    run = tmp_path / "run"
    cfg = _cfg(root, run, "joint", ckpt)
    cfg.schedule.refine_start_epoch = 1
    summary = train(cfg)
    assert summary["objects"] > 0 and np.isfinite(summary["distance"])
    cfg.epochs = 2
    train(cfg, resume=True)
    log = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in log] == [0, 1] and [r["stage"] for r in log] == [
        "estimator", "refiner",
    ]  # fmt: skip

    estimator = PoseEstimator.from_checkpoint(run / "last.pt")
    ev = evaluate_poses(estimator, root, root / "image_sets/test.txt")
    test_frames = YCBVideo(root)
    n_gt = sum(len(test_frames.frame(f).class_ids) for f in ev.estimates)
    assert len(ev.records) == n_gt == ev.summary["ALL"]["n"]
    assert all(0 <= ev.summary["ALL"][k] <= 100 for k in ("add_auc", "add_s_auc", "add_s_lt_2cm"))
    assert all(r.add_s <= r.add + 1e-12 for r in ev.records)
    frame = YCBVideo(ycb_sample_root).frame("0000/000001")  # a real frame
    found = estimator.estimate(frame.rgb, frame.depth, frame.label, frame.K)
    assert [o.class_id for o in found] == sorted(frame.class_ids)
    for o in found:
        assert o.estimated and np.allclose(o.R @ o.R.T, np.eye(3), atol=1e-5)
        assert 0 < o.confidence < 1 and o.quaternion_wxyz[0] >= 0
    # an object too small to sample is reported, not a crash
    one_pixel = np.zeros_like(frame.label, dtype=bool)
    one_pixel[240, 320] = True
    small = estimator.estimate(frame.rgb, frame.depth, None, frame.K, masks=[(5, one_pixel)])
    assert not small[0].estimated and "fewer than" in small[0].reason

    for name in ("0000/000001", "0000/000002"):
        out, viz = tmp_path / "est.json", tmp_path / "est.png"
        argv = ["predict", "--checkpoint", str(run / "best.pt"), "--root", str(ycb_sample_root)]
        assert main([*argv, "--frame", name, "--out", str(out), "--viz", str(viz)]) == 0
        objects = json.loads(out.read_text())["objects"]
        assert objects and all(len(o["R"]) == 3 and len(o["t"]) == 3 for o in objects)
        assert all(o["name"] and isinstance(o["symmetries"], list) for o in objects)
        assert viz.read_bytes().startswith(b"\x89PNG")


def test_bad_inputs(tiny, tmp_path: Path, ycb_sample_root, capsys):
    root, ckpt, _ = tiny
    # a SymmetryNet checkpoint is not a pose model
    with pytest.raises(CheckpointError, match="symmetrynet"):
        PoseEstimator.from_checkpoint(ckpt)
    broken = tmp_path / "broken.pt"
    broken.write_bytes(ckpt.read_bytes()[:100])
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        PoseEstimator.from_checkpoint(broken)
    argv = ["predict", "--checkpoint", str(ckpt), "--root", str(ycb_sample_root)]
    assert main([*argv, "--frame", "0000/000001"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "symmetrynet" in err[0]
    # frozen without a SymmetryNet, and out-of-range values
    with pytest.raises(ValueError, match="symnet_checkpoint"):
        _cfg(root, tmp_path, "frozen")
    with pytest.raises(ValueError, match="batch_size"):
        _cfg(root, tmp_path, "none", batch_size=0)
    assert main(["train", "--data", str(root), "--out", str(tmp_path / "x")]) == 2
    assert "--train-list" in capsys.readouterr().err

    cfg = _cfg(root, tmp_path / "run", "none")
    estimator = PoseEstimator(build_model(cfg), cfg)
    frame = YCBVideo(ycb_sample_root).frame("0000/000001")
    nan_depth = frame.depth.copy()
    nan_depth[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        estimator.estimate(frame.rgb, nan_depth, frame.label, frame.K)
    with pytest.raises(ValueError, match="millimetres"):
        estimator.estimate(frame.rgb, frame.depth * 1000, frame.label, frame.K)
    with pytest.raises(ValueError, match="label"):
        estimator.estimate(frame.rgb, frame.depth, frame.label[:10], frame.K)
    with pytest.raises(ValueError, match="K"):
        estimator.estimate(frame.rgb, frame.depth, frame.label, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="class id 30"):
        estimator.estimate(frame.rgb, frame.depth, None, frame.K, masks=[(30, frame.label > 0)])
