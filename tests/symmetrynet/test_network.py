"""SymmetryNet: shapes, order invariance, losses, assignment, training steps, prediction."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from symmetrynet.config import TrainConfig
from symmetrynet.engine.checkpoint import CheckpointError, save_checkpoint
from symmetrynet.losses import LossConfig, assign, symmetry_loss
from symmetrynet.model import ModelConfig, SymmetryNet, match_columns
from symmetrynet.predictor import SymmetryPredictor
from symmetrynet.targets import build_targets
from symmetrynet.train import train, train_step
from ycb_tools.batch import collate
from ycb_tools.dataset import PoseDataset, SampleConfig
from ycb_tools.reader import YCBVideo

SMALL = ModelConfig(color_channels=16, global_dim=64, embed_dim=8)


def _inputs(b: int, n: int, seed: int = 0, device: str = "cpu"):
    g = torch.Generator().manual_seed(seed)
    img = torch.randn(b, 3, 64, 64, generator=g)
    points = torch.randn(b, n, 3, generator=g) * 0.05 + torch.tensor([0.0, 0.0, 0.8])
    choose = torch.randint(0, 64 * 64, (b, n), generator=g)
    return img.to(device), points.to(device), choose.to(device)


@pytest.mark.parametrize(("b", "n"), [(1, 50), (4, 50), (1, 300), (4, 128)])
def test_output_shapes(b: int, n: int, device: str):
    model = SymmetryNet(SMALL).to(device).eval()
    pred = model(*_inputs(b, n, device=device))
    assert pred.type_logits.shape == (b, n, 4)
    assert pred.ref_foot.shape == (b, n, 3, 3) and pred.ref_counterpart.shape == (b, n, 3, 3)
    j = len(range(n)[match_columns(n, SMALL.match_points)])  # heat-map columns
    assert j == (n if n <= SMALL.match_points else -(-n // (n // SMALL.match_points)))
    assert pred.ref_match.shape == (b, 3, n, j) and pred.rot_match.shape == (b, 1, n, j)
    assert pred.centre.shape == (b, n, 3)
    assert pred.rot_order.shape == (b, n, 1, 10)
    torch.testing.assert_close(pred.rot_axis.norm(dim=-1), torch.ones(b, n, 1, device=device))
    torch.testing.assert_close(pred.ref_normal.norm(dim=-1), torch.ones(b, n, 3, device=device))


def test_paper_normals_follow_the_counterpart_offsets():
    """Without explicit normals the plane normal is the direction of Q_i - P_i (the paper)."""
    torch.manual_seed(0)
    paper = SymmetryNet(ModelConfig(**{**SMALL.__dict__, "explicit_normals": False})).eval()
    explicit = SymmetryNet(SMALL).eval()
    inputs = _inputs(2, 40)
    with torch.no_grad():
        pred = paper(*inputs, matches=False)
        own = explicit(*inputs, matches=False)
    direction = torch.nn.functional.normalize(pred.ref_counterpart, dim=-1)
    torch.testing.assert_close(pred.ref_normal, direction)
    assert explicit.out.out_channels == paper.out.out_channels + 9  # 3 slots x 3
    cos = (own.ref_normal * torch.nn.functional.normalize(own.ref_counterpart, dim=-1)).sum(-1)
    assert cos.abs().min() < 0.99  # an untrained explicit head is not tied to the offsets


def test_pooled_feature_ignores_point_order():
    model = SymmetryNet(SMALL).eval()
    img, points, choose = _inputs(2, 80)
    perm = torch.randperm(80)
    with torch.no_grad():
        a = model(img, points, choose)
        b = model(img, points[:, perm], choose[:, perm])
    torch.testing.assert_close(a.ref_foot[:, perm], b.ref_foot, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(a.type_logits[:, perm], b.type_logits, atol=1e-5, rtol=1e-4)


def test_batch_equals_single_samples():
    model = SymmetryNet(SMALL).eval()
    img, points, choose = _inputs(3, 60)
    with torch.no_grad():
        batched = model(img, points, choose)
        single = model(img[1:2], points[1:2], choose[1:2])
    torch.testing.assert_close(
        batched.ref_counterpart[1:2], single.ref_counterpart, atol=1e-5, rtol=1e-4
    )


def test_assignment_recovers_shuffled_slots():
    rng = np.random.default_rng(0)
    k = 3
    base = torch.tensor(rng.uniform(0, 1, (k, k)) + 10 * np.eye(k))[None]  # slot m ~ GT m
    perm = torch.tensor([2, 0, 1])
    out = assign(base[:, perm], torch.ones(1, k, dtype=torch.bool))
    assert out[0].tolist() == perm.tolist()
    out = assign(base[:, perm], torch.tensor([[True, False, True]]))
    assert sorted(out[0].tolist()) == [-1, 0, 2]
    assert out[0, 1] == 0 and out[0, 0] == 2  # slot holding GT 2 and GT 0 keep them


@pytest.fixture(scope="module")
def synthetic_batch(tmp_path_factory, render_dataset):
    """A small rendered dataset and one batch of it."""
    names = ("003_cracker_box", "005_tomato_soup_can", "024_bowl", "025_mug", "061_foam_brick")
    root = render_dataset(tmp_path_factory.mktemp("symnet") / "data", names, 6, 5)
    ds = PoseDataset([(root, root / "image_sets" / "train.txt")], SampleConfig(num_points=96))
    torch.manual_seed(0)
    batch = next(iter(DataLoader(ds, batch_size=4, shuffle=True, collate_fn=collate)))
    return root, batch


def _cfg(root: Path, out: Path, **kw) -> TrainConfig:
    cfg = TrainConfig(
        data=str(root), train_list=str(root / "image_sets/train.txt"),
        val_list=str(root / "image_sets/test.txt"), out=str(out), epochs=1, batch_size=4,
        lr=1e-3, max_val_samples=8, device="cpu", model=SMALL, **kw,
    )  # fmt: skip
    cfg.predict.num_points = 96
    return cfg


def test_every_loss_has_finite_gradients(synthetic_batch):
    _, batch = synthetic_batch
    model = SymmetryNet(SMALL)
    pred = model(batch.img, batch.points, batch.choose)
    targets = build_targets(batch.points, batch, SMALL.max_order)
    parts = symmetry_loss(batch.points, pred, targets, LossConfig())
    for name in ("type", "presence", "ref_reg", "ref_cp", "rot_reg", "rot_cp"):
        model.zero_grad()
        assert torch.isfinite(parts[name]) and parts[name] > 0, name
        parts[name].backward(retain_graph=True)
        grads = [p.grad for p in model.parameters() if p.grad is not None]
        assert grads and all(torch.isfinite(g).all() for g in grads), name


def test_targets_are_consistent(synthetic_batch):
    _, batch = synthetic_batch
    t = build_targets(batch.points, batch, 10)
    valid = t.ref_valid
    # the foot is halfway to the counterpart, and both lie on / mirror about the GT plane
    torch.testing.assert_close(2 * t.ref_foot[valid], t.ref_counterpart[valid], atol=1e-6, rtol=0)
    axis_ok = t.rot_valid
    along = (t.rot_foot[axis_ok] * t.rot_axis[axis_ok][:, None]).sum(-1)
    assert along.abs().max() < 1e-6  # foot offsets are perpendicular to the axis
    assert set(t.type.tolist()) <= {0, 1, 2, 3}


def test_training_steps_lower_the_loss(synthetic_batch):
    root, batch = synthetic_batch
    cfg = _cfg(root, root.parent / "unused")
    torch.manual_seed(0)
    model = SymmetryNet(SMALL)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    first = train_step(model, optimizer, batch, cfg)["total"]
    for _ in range(15):
        last = train_step(model, optimizer, batch, cfg)["total"]
    assert last < 0.7 * first


@pytest.mark.parametrize("ablation", [{}, {"use_rgb": False, "counterparts": False}])
def test_train_command_and_predict(synthetic_batch, tmp_path: Path, ablation, ycb_sample_root):
    root, _ = synthetic_batch
    cfg = _cfg(root, tmp_path / "run")
    cfg.model = ModelConfig(**{**SMALL.__dict__, **ablation})
    summary = train(cfg)
    assert {"score", "objects"} <= set(summary) and summary["objects"] > 0
    log = [json.loads(line) for line in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    assert len(log) == 1 and np.isfinite(log[0]["train"]["total"])
    predictor = SymmetryPredictor.from_checkpoint(tmp_path / "run" / "best.pt")
    assert predictor.model.config.use_rgb == cfg.model.use_rgb
    frame = YCBVideo(ycb_sample_root).frame("0000/000001")  # a real frame
    found = predictor.predict(frame.rgb, frame.depth, frame.mask(14), frame.K)
    assert all(0.0 <= s.confidence <= 1.0 for s in found)
    # resume: one more epoch continues from the checkpoint
    cfg.epochs = 2
    train(cfg, resume=True)
    log = (tmp_path / "run" / "log.jsonl").read_text().splitlines()
    assert [json.loads(line)["epoch"] for line in log] == [0, 1]


def test_predict_command_on_real_frames(synthetic_batch, tmp_path: Path, ycb_sample_root):
    from symmetrynet.cli import main

    root, _ = synthetic_batch
    train(_cfg(root, tmp_path / "run"))
    ckpt = str(tmp_path / "run" / "best.pt")
    for frame, cid in (("0000/000001", 8), ("0000/000002", 21)):
        out, viz = tmp_path / f"{cid}.json", tmp_path / f"{cid}.png"
        argv = ["predict", "--checkpoint", ckpt, "--root", str(ycb_sample_root), "--frame", frame]
        assert main([*argv, "--class-id", str(cid), "--out", str(out), "--viz", str(viz)]) == 0
        data = json.loads(out.read_text())
        assert isinstance(data["symmetries"], list)
        for s in data["symmetries"]:
            assert s["type"] in ("reflection", "rotation") and len(s["point"]) == 3
        assert viz.read_bytes().startswith(b"\x89PNG")


def test_bad_inputs(tmp_path: Path, ycb_sample_root, capsys):
    predictor = SymmetryPredictor(SymmetryNet(SMALL))
    frame = YCBVideo(ycb_sample_root).frame("0000/000001")
    rgb, depth, mask, K = frame.rgb, frame.depth, frame.mask(8), frame.K
    cases = [
        ((rgb, depth, np.zeros_like(mask), K), "mask is empty"),
        ((rgb, np.where(mask, np.nan, depth), mask, K), "NaN"),
        ((rgb, np.zeros_like(depth), mask, K), "0 everywhere inside the mask"),
        ((rgb, depth * 1000, mask, K), "millimetres"),
        ((rgb[:100], depth, mask, K), "depth must be"),
        ((rgb, depth, mask, np.zeros((3, 3))), "K"),
    ]
    for args, message in cases:
        with pytest.raises(ValueError, match=message):
            predictor.predict(*args)
    tiny = np.zeros_like(mask)
    rows, cols = np.nonzero(mask & (depth > 0))
    tiny[rows[:10], cols[:10]] = True
    with pytest.raises(ValueError, match="fewer than 50"):
        predictor.predict(rgb, depth, tiny, K)
    # checkpoints: missing, corrupt, another model
    from symmetrynet.cli import main

    base = ["predict", "--root", str(ycb_sample_root), "--frame", "0000/000001", "--class-id", "8"]
    assert main([*base, "--checkpoint", str(tmp_path / "none.pt")]) == 2
    assert "not found" in capsys.readouterr().err
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    assert main([*base, "--checkpoint", str(tmp_path / "bad.pt")]) == 2
    assert "not a readable checkpoint" in capsys.readouterr().err
    save_checkpoint(tmp_path / "other.pt", "densefusion", {"model": {}})
    assert main([*base, "--checkpoint", str(tmp_path / "other.pt")]) == 2
    err = capsys.readouterr().err
    assert "holds a 'densefusion' model" in err and "Traceback" not in err
    with pytest.raises(CheckpointError):
        SymmetryPredictor.from_checkpoint(tmp_path / "bad.pt")


# ---------------------------------------------------------------------------- recipe parts


def _batch_of(ref: list, rot: list, t=(0.0, 0.0, 0.8)) -> dict:
    """A one-sample batch's GT symmetries: ref = [(point, normal)], rot = [(point, axis)]."""

    def padded(items, k):
        p, d = torch.zeros(1, k, 3), torch.zeros(1, k, 3)
        for i, (a, b) in enumerate(items):
            p[0, i], d[0, i] = torch.tensor(a), torch.tensor(b)
        return p, d, torch.arange(k)[None] < len(items)

    rp, rn, rv = padded(ref, 3)
    ap, aa, av = padded(rot, 1)
    return {"ref_point": rp, "ref_normal": rn, "ref_valid": rv, "rot_point": ap,
            "rot_axis": aa, "rot_valid": av, "t": torch.tensor([t])}  # fmt: skip


def _centre(b: dict) -> torch.Tensor:
    from symmetrynet.targets import symmetry_centre

    keys = ("ref_point", "ref_normal", "ref_valid", "rot_point", "rot_axis", "rot_valid", "t")
    return symmetry_centre(*(b[k] for k in keys))[0]


def test_symmetry_centre_is_where_the_symmetries_meet():
    c = [0.01, -0.02, 0.7]
    box = _batch_of([(c, [1, 0, 0]), (c, [0, 1, 0]), (c, [0, 0, 1])], [])
    torch.testing.assert_close(_centre(box), torch.tensor(c), atol=5e-5, rtol=0)
    can = _batch_of([(c, [0, 0, 1])], [(c, [0, 0, 1])])  # plane across the axis
    torch.testing.assert_close(_centre(can), torch.tensor(c), atol=5e-5, rtol=0)
    # one plane: the origin's foot on it; none: the origin
    one = _centre(_batch_of([(c, [1, 0, 0])], [], t=(0.05, 0.0, 0.8)))
    torch.testing.assert_close(one, torch.tensor([0.01, 0.0, 0.8]), atol=1e-4, rtol=0)
    none = _centre(_batch_of([], [], t=(0.05, 0.0, 0.8)))
    torch.testing.assert_close(none, torch.tensor([0.05, 0.0, 0.8]), atol=1e-6, rtol=0)


def test_robust_loss_shapes():
    from symmetrynet.losses import direction_loss, distance_loss

    cfg = LossConfig()  # robust, delta 1 cm, angles in 0.1 rad
    err = torch.tensor([[0.005, 0.0, 0.0], [0.0, 0.03, 0.0], [0.0, 0.0, 0.0]], requires_grad=True)
    loss = distance_loss(err, cfg)
    torch.testing.assert_close(loss, torch.tensor([0.125, 2.5, 0.0]), atol=1e-6, rtol=0)
    loss.sum().backward()
    assert torch.isfinite(err.grad).all() and err.grad[2].abs().max() == 0
    # the gradient does not vanish as the error shrinks (squared: it does)
    small = torch.tensor([[0.02, 0.0, 0.0]])
    sq = distance_loss(small, LossConfig(shape="squared"))
    torch.testing.assert_close(sq, torch.tensor([0.04]), atol=1e-7, rtol=0)
    a = math.radians(3)
    tilted = torch.tensor([[math.cos(a), math.sin(a), 0.0]])
    for n in ([1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]):  # sign-free
        got = direction_loss(tilted, torch.tensor([n]), cfg)
        torch.testing.assert_close(got, torch.tensor([a / 0.1]), atol=1e-5, rtol=0)
    with pytest.raises(ValueError, match="shape"):
        LossConfig(shape="l2")


def test_without_heat_maps_the_counterpart_regression_stays(synthetic_batch):
    _, batch = synthetic_batch
    cfg = ModelConfig(**{**SMALL.__dict__, "counterparts": False})
    pred = SymmetryNet(cfg)(batch.img, batch.points, batch.choose)
    assert pred.ref_match is None and pred.rot_match is None
    targets = build_targets(batch.points, batch, cfg.max_order, matches=False)
    parts = symmetry_loss(batch.points, pred, targets, LossConfig())
    assert parts["ref_cp"] > 0 and parts["centre"] > 0


def test_heat_maps_use_detached_geometry_and_fewer_columns(synthetic_batch):
    _, batch = synthetic_batch
    model = SymmetryNet(ModelConfig(**{**SMALL.__dict__, "match_points": 32}))
    pred = model(batch.img, batch.points, batch.choose)
    n = batch.points.shape[1]
    j = len(range(n)[match_columns(n, 32)])
    assert pred.ref_match.shape[-1] == j == 32 < n
    targets = build_targets(batch.points, batch, SMALL.max_order, match_points=32)
    assert targets.ref_match.shape[-1] == j and targets.rot_match.shape[-1] == j
    pred.ref_match.sum().backward(retain_graph=True)
    start = sum(list(model.sizes.values())[: list(model.sizes).index("ref_counterpart")])
    rows = slice(start, start + model.sizes["ref_counterpart"])
    assert model.out.weight.grad[rows].abs().max() == 0  # no pull on the counterparts
    embed = list(model.sizes).index("ref_embed")
    start = sum(list(model.sizes.values())[:embed])
    assert model.out.weight.grad[start : start + model.sizes["ref_embed"]].abs().max() > 0


def test_roll_augmentation_turns_cloud_pose_and_symmetries_together(synthetic_batch):
    root, _ = synthetic_batch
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


def test_export_writes_half_weights_that_predict_the_same(synthetic_batch, tmp_path: Path):
    from symmetrynet.cli import main
    from symmetrynet.engine.checkpoint import load_checkpoint

    root, batch = synthetic_batch
    train(_cfg(root, tmp_path / "run"))
    out = tmp_path / "weights.pt"
    args = ["export", "--checkpoint", str(tmp_path / "run" / "last.pt"), "--out", str(out)]
    assert main([*args, "--inference-defaults"]) == 0
    data = load_checkpoint(out, "symmetrynet")
    assert set(data) == {"kind", "config", "model", "val", "epoch"}  # no optimiser, no RNG
    assert all(v.dtype == torch.float16 for v in data["model"].values() if v.is_floating_point())
    assert data["config"]["predict"]["verification"] == {
        "margin": 0.01, "max_fraction": 0.05, "window": 5, "single_thread": True,
    }  # fmt: skip
    full = SymmetryPredictor.from_checkpoint(tmp_path / "run" / "last.pt").model
    half = SymmetryPredictor.from_checkpoint(out).model
    with torch.no_grad():
        a = full(batch.img, batch.points, batch.choose, matches=False)
        b = half(batch.img, batch.points, batch.choose, matches=False)
    torch.testing.assert_close(b.ref_normal, a.ref_normal, atol=0.02, rtol=0)
    torch.testing.assert_close(b.centre, a.centre, atol=2e-3, rtol=0)
    assert out.stat().st_size < 0.6 * (tmp_path / "run" / "last.pt").stat().st_size
