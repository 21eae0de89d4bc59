"""``ycb-eval pose`` and ``ycb-eval symmetry`` end to end on the real sample frames: results
folders with known answers, tiny untrained checkpoints, and bad inputs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation as ScipyRotation

from densefusion_sym.build import CHECKPOINT_KIND, build_model
from densefusion_sym.config import TrainConfig
from symmetrynet.config import TrainConfig as SymTrainConfig
from symmetrynet.engine.checkpoint import save_checkpoint
from symmetrynet.model import ModelConfig, SymmetryNet
from symmetrynet.predictor import CHECKPOINT_KIND as SYMNET_KIND
from ycb_eval.cli import main
from ycb_eval.pose_metrics import add, add_s, auc, lt_2cm
from ycb_tools import registry
from ycb_tools.files import write_bytes_atomic
from ycb_tools.reader import YCBVideo, read_mask
from ycb_tools.writer import encode_png, write_frame

FRAMES = ("0000/000001", "0000/000002", "data_syn/000000")
PNG = b"\x89PNG\r\n\x1a\n"
KEYS = ("add_auc", "add_s_auc", "add_or_s_auc", "add_s_lt_2cm")


@pytest.fixture(scope="module")
def setup(tmp_path_factory, ycb_sample_root):
    """The dataset, a list of the three sample frames and two tiny untrained checkpoints."""
    base = tmp_path_factory.mktemp("ycb_eval_cli")
    list_file = base / "frames.txt"
    list_file.write_text("\n".join(FRAMES) + "\n")
    torch.manual_seed(0)
    cfg = TrainConfig(
        data="unused", train_list="unused", sym="none", num_points=64, crop_size=64, device="cpu"
    )
    dfsym = save_checkpoint(
        base / "dfsym.pt",
        CHECKPOINT_KIND,
        {"config": cfg.to_dict(), "model": build_model(cfg).state_dict()},
    )
    small = ModelConfig(color_channels=16, global_dim=32, embed_dim=4)
    sym_cfg = SymTrainConfig(model=small)
    sym_cfg.predict.num_points = 300
    sym_cfg.predict.crop_size = 64
    symnet = save_checkpoint(
        base / "symnet.pt",
        SYMNET_KIND,
        {"config": sym_cfg.to_dict(), "model": SymmetryNet(small).state_dict()},
    )
    return YCBVideo(ycb_sample_root), list_file, dfsym, symnet


def _write_results(out: Path, dataset: YCBVideo, perturb=None, drop=()) -> Path:
    """GT poses as dfsym predict JSONs, ``out/<frame name>.json``; ``perturb(frame, cid)``
    gives another (R, t); ``drop`` holds (frame, class id) pairs left out."""
    for name in FRAMES:
        frame = dataset.frame(name)
        objects = []
        for cid in frame.class_ids:
            if (name, cid) in drop:
                continue
            R, t = perturb(frame, cid) if perturb else (frame.R(cid), frame.t(cid))
            objects.append(
                {
                    "class_id": cid,
                    "name": registry.class_name(cid),
                    "R": R.tolist(),
                    "t": t.tolist(),
                    "confidence": 1.0,
                }
            )
        path = out / f"{frame.name}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"objects": objects}))
    return out


def _pose(setup, out: Path, *extra: str) -> dict:
    dataset, list_file, *_ = setup
    argv = ["pose", "--root", str(dataset.root), "--list", str(list_file), "--out", str(out)]
    assert main([*argv, *extra]) == 0
    return json.loads((out / "metrics.json").read_text())


def test_perfect_results_score_100_and_a_missed_object_its_share(setup, tmp_path, capsys):
    dataset = setup[0]
    metrics = _pose(
        setup, tmp_path / "r", "--results", str(_write_results(tmp_path / "p", dataset))
    )
    n = sum(len(dataset.frame(f).class_ids) for f in FRAMES)
    assert metrics["ALL"]["n"] == n == 12
    assert len(metrics) == 8 + 2  # 8 classes, ALL, MEAN
    for name, entry in metrics.items():
        assert all(entry[k] == pytest.approx(100.0) for k in KEYS), name
    printed = capsys.readouterr().out
    assert "| ALL | 100.0 | 100.0 | 100.0 | 12 |" in printed

    mug = registry.class_id("025_mug")
    drop = {("0000/000001", mug)}
    results = _write_results(tmp_path / "q", dataset, drop=drop)
    metrics = _pose(setup, tmp_path / "s", "--results", str(results))
    distances = [0.0] * (n - 1) + [np.inf]
    assert metrics["ALL"]["n"] == n
    for key in ("add_auc", "add_s_auc", "add_or_s_auc"):
        assert metrics["ALL"][key] == pytest.approx(auc(distances)) == pytest.approx(100 * 11 / 12)
        assert metrics["025_mug"][key] == pytest.approx(auc([0.0, np.inf])) == pytest.approx(50.0)
    assert metrics["ALL"]["add_s_lt_2cm"] == pytest.approx(lt_2cm(distances))
    assert metrics["009_gelatin_box"]["add_auc"] == pytest.approx(100.0)
    md = (tmp_path / "s" / "report.md").read_text()
    assert "| 025_mug | 50.0 | 50.0 | 50.0 | 2 |" in md


def _turned(frame, cid: int, dataset: YCBVideo) -> tuple[np.ndarray, np.ndarray]:
    """The GT pose turned by 60 degrees about the model's z axis through its box centre."""
    pts = dataset.model_points(cid)
    c = (pts.min(0) + pts.max(0)) / 2
    Rz = ScipyRotation.from_rotvec([0.0, 0.0, np.deg2rad(60.0)]).as_matrix()
    R, t = frame.R(cid), frame.t(cid)
    return R @ Rz, t + R @ (c - Rz @ c)


def test_symmetric_lists_choose_add_s_for_their_classes(setup, tmp_path):
    dataset = setup[0]
    mug, brick = registry.class_id("025_mug"), registry.class_id("061_foam_brick")

    def perturb(frame, cid):
        return _turned(frame, cid, dataset) if cid in (mug, brick) else (frame.R(cid), frame.t(cid))

    results = _write_results(tmp_path / "p", dataset, perturb)
    d = {mug: ([], []), brick: ([], [])}  # ADD, ADD-S per class
    for name in FRAMES:
        frame = dataset.frame(name)
        for cid in d:
            if cid in frame.class_ids:
                args = (*perturb(frame, cid), frame.R(cid), frame.t(cid), dataset.model_points(cid))
                d[cid][0].append(add(*args))
                d[cid][1].append(add_s(*args))
    for cid in d:  # the perturbation separates the two metrics
        assert auc(d[cid][0]) < auc(d[cid][1]) - 5

    posecnn = _pose(setup, tmp_path / "a", "--results", str(results))  # 061 listed, 025 not
    bop = _pose(setup, tmp_path / "b", "--results", str(results), "--symmetric-list", "bop")
    assert posecnn["025_mug"]["add_or_s_auc"] == pytest.approx(auc(d[mug][0]))
    assert bop["025_mug"]["add_or_s_auc"] == pytest.approx(auc(d[mug][1]))
    for m in (posecnn, bop):
        assert m["061_foam_brick"]["add_or_s_auc"] == pytest.approx(auc(d[brick][1]))
        assert m["025_mug"]["add_auc"] == pytest.approx(auc(d[mug][0]))
        assert m["025_mug"]["add_s_auc"] == pytest.approx(auc(d[mug][1]))
    others = [0.0] * (12 - 4)
    pooled = {
        "posecnn": others + d[mug][0] + d[brick][1],
        "bop": others + d[mug][1] + d[brick][1],
    }
    assert posecnn["ALL"]["add_or_s_auc"] == pytest.approx(auc(pooled["posecnn"]))
    assert bop["ALL"]["add_or_s_auc"] == pytest.approx(auc(pooled["bop"]))


def test_pose_checkpoint_end_to_end_with_bop_export_and_a_mask_folder(setup, tmp_path, capsys):
    dataset, _, dfsym, _ = setup
    csv = tmp_path / "bop" / "results.csv"
    gt = _pose(
        setup,
        tmp_path / "gt",
        "--checkpoint",
        str(dfsym),
        "--max-frames",
        "1",
        "--export-bop",
        str(csv),
        "--no-refine",
    )
    for name in ("metrics.json", "report.md", "accuracy_add_s.png", "accuracy_add_or_s.png"):
        assert (tmp_path / "gt" / name).is_file()
    for name in ("accuracy_add_s.png", "accuracy_add_or_s.png"):
        assert (tmp_path / "gt" / name).read_bytes()[:8] == PNG
    assert gt["ALL"]["n"] == 3 and set(gt) == {
        "009_gelatin_box",
        "025_mug",
        "061_foam_brick",
        "ALL",
        "MEAN",
    }
    assert all(0.0 <= gt["ALL"][k] <= 100.0 for k in KEYS)
    lines = csv.read_text().splitlines()
    assert lines[0] == "scene_id,im_id,obj_id,score,R,t,time" and len(lines) == 1 + 3
    rows = [line.split(",") for line in lines[1:]]
    assert sorted(int(r[2]) for r in rows) == [8, 14, 21]
    assert all(r[0] == "0" and r[1] == "1" and float(r[6]) > 0 for r in rows)
    assert len({r[6] for r in rows}) == 1  # one time per image
    assert "| ALL |" in capsys.readouterr().out

    # a segmentation folder without the mug: the mug is missed, the others are unchanged
    masks = tmp_path / "masks"
    label = read_mask(dataset.root / "data/0000/000001-label.png").copy()
    label[label == registry.class_id("025_mug")] = 0
    (masks / "data/0000").mkdir(parents=True)
    path = masks / "data/0000/000001-label.png"
    write_bytes_atomic(path, encode_png(label, path))
    seg = _pose(
        setup,
        tmp_path / "seg",
        "--checkpoint",
        str(dfsym),
        "--max-frames",
        "1",
        "--masks",
        str(masks),
        "--no-refine",
    )
    assert seg["025_mug"]["n"] == 1 and all(seg["025_mug"][k] == 0.0 for k in KEYS)
    for name in ("009_gelatin_box", "061_foam_brick"):
        assert all(seg[name][k] == pytest.approx(gt[name][k], abs=1e-6) for k in KEYS)


def test_symmetry_end_to_end_with_the_geometric_baseline(setup, tmp_path, capsys):
    dataset, _, _, symnet = setup
    # a copy of real frame 0000/000001 whose mug keeps only 10 labelled pixels
    frame = dataset.frame("0000/000001")
    mug = registry.class_id("025_mug")
    rows, cols = np.nonzero(frame.label == mug)
    frame.label[rows[10:], cols[10:]] = 0
    root = tmp_path / "root"
    write_frame(root, frame)
    list_file = tmp_path / "one.txt"
    list_file.write_text("0000/000001\n")
    out = tmp_path / "sym"
    argv = [
        "symmetry",
        "--root",
        str(root),
        "--list",
        str(list_file),
        "--checkpoint",
        str(symnet),
        "--out",
        str(out),
        "--baseline",
        "geometric",
        "--threshold",
        "released",
    ]
    assert main(argv) == 0
    data = json.loads((out / "symmetry.json").read_text())
    assert data["objects"] == 2 and data["skipped"] == 1
    assert data["skipped_objects"][0]["class_id"] == mug
    assert "fewer than 50" in data["skipped_objects"][0]["reason"]
    assert data["error_threshold"] == pytest.approx(np.tan(np.deg2rad(15)))
    # GT: 009_gelatin_box three planes, 061_foam_brick two
    assert data["reflection"]["num_gt"] == 3 + 2 and data["rotation"]["num_gt"] == 0
    for who in (data, data["baseline"]):
        for kind in ("reflection", "rotation"):
            e = who[kind]
            assert {"ap", "best_f1", "precision", "recall", "threshold", "curve"} <= set(e)
            assert 0.0 <= e["ap"] <= 1.0
    assert data["baseline"]["name"] == "geometric"
    for name in ("pr_reflection.png", "pr_rotation.png"):
        assert (out / name).read_bytes()[:8] == PNG
    printed = capsys.readouterr().out
    assert "reflection geometric AP" in printed and "2 objects, 1 skipped" in printed
    assert "released convention" in printed

    # metrics.json: the same data, with both conventions pooled and per class
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics == data
    for who in (metrics, metrics["baseline"]):
        conventions = who["conventions"]
        assert set(conventions) == {"paper", "released"}
        assert conventions["paper"]["error_threshold"] == pytest.approx(0.25)
        assert conventions["released"]["error_threshold"] == pytest.approx(np.tan(np.deg2rad(15)))
        for c in conventions.values():
            assert c["reflection"]["num_gt"] == 5 and c["rotation"]["num_gt"] == 0
            for kind in ("reflection", "rotation"):
                assert {"ap", "best_f1", "precision", "recall", "curve"} <= set(c[kind])
            assert sorted(c["per_class"]) == ["009_gelatin_box", "061_foam_brick"]
            for name, n_gt in (("009_gelatin_box", 3), ("061_foam_brick", 2)):
                e = c["per_class"][name]
                assert e["objects"] == 1 and e["reflection"]["objects"] == 1
                assert e["reflection"]["num_gt"] == n_gt and e["rotation"]["num_gt"] == 0
                assert {"ap", "best_f1", "precision", "recall"} <= set(e["reflection"])
    md = (out / "report.md").read_text()
    assert md.startswith("# YCB-Video symmetry evaluation\n")
    assert "## Convention: paper" in md and "## Convention: released" in md
    assert "Per class, geometric (released)" in md and "| 061_foam_brick | 1 | 2 |" in md

    assert main([*argv[:-4], "--max-objects", "1"]) == 0
    data = json.loads((out / "symmetry.json").read_text())
    assert data["objects"] == 1 and "baseline" not in data


def _fails(argv: list[str], capsys, match: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"ycb-eval {argv[0]}: error: ") and match in err[0], err[0]


@pytest.mark.parametrize(
    "case",
    [
        "missing list",
        "absent frame",
        "missing result",
        "wrong kind",
        "out under a file",
        "masks with results",
    ],
)
def test_pose_bad_inputs_exit_2_with_one_line(setup, tmp_path, capsys, case):
    dataset, list_file, _, symnet = setup
    results = _write_results(tmp_path / "res", dataset)
    out = tmp_path / "out"
    argv = [
        "pose",
        "--root",
        str(dataset.root),
        "--list",
        str(list_file),
        "--out",
        str(out),
        "--results",
        str(results),
    ]
    if case == "missing list":
        argv[4], match = str(tmp_path / "nope.txt"), "cannot read list file"
    elif case == "absent frame":
        bad = tmp_path / "bad.txt"
        bad.write_text("0000/000001\n0048/000001\n")
        argv[4], match = str(bad), "frame data/0048/000001 is not in"
    elif case == "missing result":
        (results / "data/0000/000002.json").unlink()
        match = "000002.json: results file not found"
    elif case == "wrong kind":
        argv[-2:], match = ["--checkpoint", str(symnet)], "holds a 'symmetrynet' model"
    elif case == "out under a file":
        (tmp_path / "file").write_text("x")
        out = tmp_path / "file" / "out"
        argv[6], match = str(out), "cannot create the folder"
    else:
        argv += ["--masks", str(tmp_path)]
        match = "--masks applies to --checkpoint only"
    _fails(argv, capsys, match)
    assert not (out / "metrics.json").exists()


def test_bad_result_files_and_symmetry_inputs_exit_2(setup, tmp_path, capsys):
    dataset, list_file, dfsym, symnet = setup
    results = _write_results(tmp_path / "res", dataset)
    (results / "data/0000/000002.json").write_text('{"objects": [{"class_id": 8, "R": [1, 2]}]}')
    out = tmp_path / "out"
    pose = ["pose", "--root", str(dataset.root), "--list", str(list_file), "--out", str(out)]
    _fails([*pose, "--results", str(results)], capsys, "000002.json: objects[0]")
    assert not (out / "metrics.json").exists()

    sym = ["symmetry", "--root", str(dataset.root), "--list", str(list_file), "--out", str(out)]
    _fails([*sym, "--checkpoint", str(dfsym)], capsys, "holds a 'densefusion_sym' model")
    _fails([*sym, "--checkpoint", str(tmp_path / "none.pt")], capsys, "checkpoint file not found")
    bad = tmp_path / "bad.txt"
    bad.write_text("data_syn/999999\n")
    sym[4] = str(bad)
    _fails([*sym, "--checkpoint", str(symnet)], capsys, "data_syn/999999 is not in")
    assert not (out / "symmetry.json").exists()


def test_max_frames_takes_the_first_listed_frames(setup, tmp_path):
    dataset = setup[0]
    results = _write_results(tmp_path / "res", dataset)
    metrics = _pose(setup, tmp_path / "o", "--results", str(results), "--max-frames", "2")
    assert metrics["ALL"]["n"] == 6 and "003_cracker_box" not in metrics
