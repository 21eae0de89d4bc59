"""ycb_eval.cli: ``ycb-eval pose`` / ``symmetry`` on real frames, known answers, bad inputs."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path
from types import SimpleNamespace

import cv2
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


def test_perfect_results_score_100(setup, tmp_path, capsys):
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


def test_a_missed_object_costs_its_share(setup, tmp_path):
    dataset = setup[0]
    n = sum(len(dataset.frame(f).class_ids) for f in FRAMES)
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
    assert "| 025_mug | (50.0) | (50.0) | (50.0) | 2 |" in md  # 2 instances: marked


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


def _run(argv: list[str]) -> tuple[int, str]:
    """``ycb-eval`` with its stdout captured: (exit code, what it printed)."""
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        code = main(argv)
    return code, buffer.getvalue()


@pytest.fixture(scope="module")
def checkpoint_runs(setup, tmp_path_factory):
    """``ycb-eval pose --checkpoint`` of the tiny untrained model on the first frame, with the
    GT masks and a BOP export, and with a mask folder whose label has no mug."""
    dataset, list_file, dfsym, _ = setup
    base = tmp_path_factory.mktemp("pose_checkpoint")
    argv = ["pose", "--root", str(dataset.root), "--list", str(list_file), "--checkpoint",
            str(dfsym), "--max-frames", "1", "--no-refine"]  # fmt: skip
    csv = base / "bop" / "results.csv"
    gt_code, printed = _run([*argv, "--out", str(base / "gt"), "--export-bop", str(csv)])
    # a segmentation folder without the mug: the mug is missed, the others are unchanged
    masks = base / "masks"
    label = read_mask(dataset.root / "data/0000/000001-label.png").copy()
    label[label == registry.class_id("025_mug")] = 0
    (masks / "data/0000").mkdir(parents=True)
    path = masks / "data/0000/000001-label.png"
    write_bytes_atomic(path, encode_png(label, path))
    seg_code, _ = _run([*argv, "--out", str(base / "seg"), "--masks", str(masks)])
    return SimpleNamespace(
        codes=(gt_code, seg_code), printed=printed, csv=csv, gt_dir=base / "gt",
        gt=json.loads((base / "gt" / "metrics.json").read_text()),
        seg=json.loads((base / "seg" / "metrics.json").read_text()),
    )  # fmt: skip


def test_pose_checkpoint_runs_exit_0(checkpoint_runs):
    assert checkpoint_runs.codes == (0, 0)


def test_pose_checkpoint_writes_the_report_files(checkpoint_runs):
    out = checkpoint_runs.gt_dir
    for name in ("metrics.json", "report.md", "accuracy_add_s.png", "accuracy_add_or_s.png"):
        assert (out / name).is_file()
    for name in ("accuracy_add_s.png", "accuracy_add_or_s.png"):
        assert (out / name).read_bytes()[:8] == PNG
        h, w = cv2.imread(str(out / name)).shape[:2]
        assert w >= 400 and h >= 300
    assert json.loads((out / "metrics.json").read_text()) == checkpoint_runs.gt


def test_pose_checkpoint_scores_the_objects_of_the_first_frame(checkpoint_runs):
    gt = checkpoint_runs.gt
    assert gt["ALL"]["n"] == 3 and set(gt) == {
        "009_gelatin_box",
        "025_mug",
        "061_foam_brick",
        "ALL",
        "MEAN",
    }
    assert all(0.0 <= gt["ALL"][k] <= 100.0 for k in KEYS)


def test_pose_checkpoint_bop_export(checkpoint_runs):
    lines = checkpoint_runs.csv.read_text().splitlines()
    assert lines[0] == "scene_id,im_id,obj_id,score,R,t,time" and len(lines) == 1 + 3
    rows = [line.split(",") for line in lines[1:]]
    assert sorted(int(r[2]) for r in rows) == [8, 14, 21]
    assert all(r[0] == "0" and r[1] == "1" and float(r[6]) > 0 for r in rows)
    assert len({r[6] for r in rows}) == 1  # one time per image


def test_pose_checkpoint_prints_the_table_and_the_export(checkpoint_runs):
    printed = checkpoint_runs.printed
    assert "| ALL |" in printed
    assert f"BOP19 CSV: {checkpoint_runs.csv} (3 estimates)" in printed


def test_a_mask_folder_without_the_mug_misses_it(checkpoint_runs):
    seg = checkpoint_runs.seg
    assert seg["025_mug"]["n"] == 1 and all(seg["025_mug"][k] == 0.0 for k in KEYS)


def test_a_mask_folder_leaves_the_other_objects_unchanged(checkpoint_runs):
    gt, seg = checkpoint_runs.gt, checkpoint_runs.seg
    for name in ("009_gelatin_box", "061_foam_brick"):
        assert all(seg[name][k] == pytest.approx(gt[name][k], abs=1e-6) for k in KEYS)


@pytest.fixture(scope="module")
def symmetry_run(setup, tmp_path_factory):
    """``ycb-eval symmetry`` with the geometric baseline and the released threshold on a copy
    of real frame 0000/000001 whose mug keeps only 10 labelled pixels; then the same report
    folder again with ``--max-objects 1`` and neither option."""
    dataset, _, _, symnet = setup
    base = tmp_path_factory.mktemp("symmetry")
    frame = dataset.frame("0000/000001")
    mug = registry.class_id("025_mug")
    rows, cols = np.nonzero(frame.label == mug)
    frame.label[rows[10:], cols[10:]] = 0
    root = base / "root"
    write_frame(root, frame)
    list_file = base / "one.txt"
    list_file.write_text("0000/000001\n")
    out = base / "sym"
    argv = ["symmetry", "--root", str(root), "--list", str(list_file), "--checkpoint",
            str(symnet), "--out", str(out)]  # fmt: skip
    code, printed = _run([*argv, "--baseline", "geometric", "--threshold", "released"])
    run = SimpleNamespace(
        code=code, printed=printed, out=out,
        data=json.loads((out / "symmetry.json").read_text()),
        metrics=json.loads((out / "metrics.json").read_text()),
        md=(out / "report.md").read_text(),
        pngs={name: (out / name).read_bytes() for name in ("pr_reflection.png", "pr_rotation.png")},
    )  # fmt: skip
    run.capped_code, _ = _run([*argv, "--max-objects", "1"])
    run.capped = json.loads((out / "symmetry.json").read_text())
    return run


def test_symmetry_exits_0(symmetry_run):
    assert symmetry_run.code == 0 and symmetry_run.capped_code == 0


def test_symmetry_skips_an_object_with_too_few_pixels(symmetry_run):
    data = symmetry_run.data
    assert data["objects"] == 2 and data["skipped"] == 1
    assert data["skipped_objects"][0]["class_id"] == registry.class_id("025_mug")
    assert "fewer than 50" in data["skipped_objects"][0]["reason"]


def test_symmetry_headline_uses_the_released_threshold(symmetry_run):
    assert symmetry_run.data["error_threshold"] == pytest.approx(np.tan(np.deg2rad(15)))


def test_symmetry_counts_the_gt_symmetries(symmetry_run):
    # GT: 009_gelatin_box three planes, 061_foam_brick two
    data = symmetry_run.data
    assert data["reflection"]["num_gt"] == 3 + 2 and data["rotation"]["num_gt"] == 0


def test_symmetry_entries_of_the_predictor_and_the_baseline(symmetry_run):
    data = symmetry_run.data
    for who in (data, data["baseline"]):
        for kind in ("reflection", "rotation"):
            e = who[kind]
            assert {"ap", "best_f1", "precision", "recall", "threshold", "curve"} <= set(e)
            assert 0.0 <= e["ap"] <= 1.0
    assert data["baseline"]["name"] == "geometric"


def test_symmetry_pr_plots(symmetry_run):
    for name, png in symmetry_run.pngs.items():
        assert png[:8] == PNG, name
        image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
        assert image.shape[0] >= 300 and image.shape[1] >= 400, name


def test_symmetry_prints_counts_and_both_conventions(symmetry_run):
    printed = symmetry_run.printed
    assert "reflection geometric AP" in printed and "2 objects, 1 skipped" in printed
    assert "released convention" in printed


def test_symmetry_metrics_json_is_symmetry_json(symmetry_run):
    assert symmetry_run.metrics == symmetry_run.data


def test_symmetry_metrics_hold_both_conventions_pooled(symmetry_run):
    metrics = symmetry_run.metrics
    for who in (metrics, metrics["baseline"]):
        conventions = who["conventions"]
        assert set(conventions) == {"paper", "released"}
        assert conventions["paper"]["error_threshold"] == pytest.approx(0.25)
        assert conventions["released"]["error_threshold"] == pytest.approx(np.tan(np.deg2rad(15)))
        for c in conventions.values():
            assert c["reflection"]["num_gt"] == 5 and c["rotation"]["num_gt"] == 0
            for kind in ("reflection", "rotation"):
                assert {"ap", "best_f1", "precision", "recall", "curve"} <= set(c[kind])


def test_symmetry_metrics_hold_each_class(symmetry_run):
    metrics = symmetry_run.metrics
    for who in (metrics, metrics["baseline"]):
        for c in who["conventions"].values():
            assert sorted(c["per_class"]) == ["009_gelatin_box", "061_foam_brick"]
            for name, n_gt in (("009_gelatin_box", 3), ("061_foam_brick", 2)):
                e = c["per_class"][name]
                assert e["objects"] == 1 and e["reflection"]["objects"] == 1
                assert e["reflection"]["num_gt"] == n_gt and e["rotation"]["num_gt"] == 0
                assert {"ap", "best_f1", "precision", "recall"} <= set(e["reflection"])


def test_symmetry_report_md(symmetry_run):
    md = symmetry_run.md
    assert md.startswith("# YCB-Video symmetry evaluation\n")
    assert "## Convention: paper" in md and "## Convention: released" in md
    assert "Per class, geometric (released)" in md and "| 061_foam_brick | 1 | 2 |" in md


def test_symmetry_depth_gate_reaches_the_predictor(setup, tmp_path, loaded_depth_gates):
    dataset, _, _, symnet = setup
    list_file = tmp_path / "one.txt"
    list_file.write_text("0000/000001\n")
    seen = loaded_depth_gates
    argv = ["symmetry", "--root", str(dataset.root), "--list", str(list_file), "--checkpoint",
            str(symnet), "--out", str(tmp_path / "sym"), "--max-objects", "1"]  # fmt: skip
    assert _run([*argv, "--depth-gate", "0.05"])[0] == 0
    assert seen == [0.05]


def test_symmetry_max_objects_caps_the_objects_and_no_baseline_is_scored(symmetry_run):
    assert symmetry_run.capped["objects"] == 1 and "baseline" not in symmetry_run.capped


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
        "depth gate with results",
        "icp with results",
        "mask adjustment with results",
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
    elif case == "depth gate with results":
        argv += ["--depth-gate", "0.2"]
        match = "--depth-gate applies to --checkpoint or --pretrained only"
    elif case == "icp with results":
        argv += ["--icp-iterations", "5"]
        match = "--icp-iterations applies to --checkpoint or --pretrained only"
    elif case == "mask adjustment with results":
        argv += ["--mask-adjust", "-1"]
        match = "--mask-adjust and --seed apply to --checkpoint or --pretrained only"
    else:
        argv += ["--masks", str(tmp_path)]
        match = "--masks applies to --checkpoint or --pretrained only"
    _fails(argv, capsys, match)
    assert not (out / "metrics.json").exists()


def test_a_malformed_result_file_exits_2(setup, tmp_path, capsys):
    dataset, list_file, _, _ = setup
    results = _write_results(tmp_path / "res", dataset)
    (results / "data/0000/000002.json").write_text('{"objects": [{"class_id": 8, "R": [1, 2]}]}')
    out = tmp_path / "out"
    pose = ["pose", "--root", str(dataset.root), "--list", str(list_file), "--out", str(out)]
    _fails([*pose, "--results", str(results)], capsys, "000002.json: objects[0]")
    assert not (out / "metrics.json").exists()


@pytest.mark.parametrize("case", ["pose checkpoint", "missing checkpoint", "absent frame"])
def test_symmetry_bad_inputs_exit_2_with_one_line(setup, tmp_path, capsys, case):
    dataset, list_file, dfsym, symnet = setup
    out = tmp_path / "out"
    sym = ["symmetry", "--root", str(dataset.root), "--list", str(list_file), "--out", str(out)]
    if case == "pose checkpoint":
        argv, match = [*sym, "--checkpoint", str(dfsym)], "holds a 'densefusion_sym' model"
    elif case == "missing checkpoint":
        argv, match = [*sym, "--checkpoint", str(tmp_path / "none.pt")], "checkpoint file not found"
    else:
        bad = tmp_path / "bad.txt"
        bad.write_text("data_syn/999999\n")
        sym[4] = str(bad)
        argv, match = [*sym, "--checkpoint", str(symnet)], "data_syn/999999 is not in"
    _fails(argv, capsys, match)
    assert not (out / "symmetry.json").exists()


def test_max_frames_takes_the_first_listed_frames(setup, tmp_path):
    dataset = setup[0]
    results = _write_results(tmp_path / "res", dataset)
    metrics = _pose(setup, tmp_path / "o", "--results", str(results), "--max-frames", "2")
    assert metrics["ALL"]["n"] == 6 and "003_cracker_box" not in metrics


def _subcommand(name: str):
    import argparse

    from ycb_eval.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return {a.dest: a.default for a in sub.choices[name]._actions}


def test_the_flag_defaults_are_those_of_the_functions_they_call():
    import inspect

    from densefusion_sym.evaluate import evaluate_poses
    from symmetrynet.evaluate import evaluate_symmetries

    pose = inspect.signature(evaluate_poses).parameters
    flags = _subcommand("pose")
    for dest, name in (("symmetric_list", "symmetric_list"), ("max_frames", "max_frames"),
                       ("masks", "masks"), ("mask_adjust", "mask_adjust"),
                       ("seed", "seed")):  # fmt: skip
        assert flags[dest] == pose[name].default, dest
    assert flags["no_refine"] is (not pose["refine"].default)
    symmetry = inspect.signature(evaluate_symmetries).parameters
    flags = _subcommand("symmetry")
    for dest in ("max_objects", "seed"):
        assert flags[dest] == symmetry[dest].default, dest


def test_pose_pretrained_runs_the_shipped_model_with_its_depth_gate(setup, tmp_path, monkeypatch):
    """``--pretrained plain`` estimates as PoseEstimator.pretrained("plain") does (with its
    depth gate and ICP); ``--depth-gate`` overrides the gate, ``--icp-iterations`` the ICP."""
    from densefusion_sym import estimator

    dataset, list_file, _, _ = setup
    gates, icps = [], []
    load = estimator.PoseEstimator.from_checkpoint.__func__

    def recording(cls, path, device="cpu", amp="none", depth_gate=None, icp=None):
        gates.append(depth_gate)
        icps.append(icp)
        return load(cls, path, device, amp, depth_gate, icp)

    monkeypatch.setattr(estimator.PoseEstimator, "from_checkpoint", classmethod(recording))
    argv = ["pose", "--root", str(dataset.root), "--list", str(list_file), "--pretrained",
            "plain", "--max-frames", "1", "--no-refine"]  # fmt: skip
    code, _ = _run([*argv, "--out", str(tmp_path / "a")])
    assert code == 0 and gates == [estimator.PRETRAINED_DEPTH_GATE]
    assert icps == [estimator.DEFAULT_ICP] and estimator.DEFAULT_ICP.iterations > 0
    code, _ = _run([*argv, "--out", str(tmp_path / "b"), "--depth-gate", "0"])
    assert code == 0 and gates[1:] == [0.0]
    code, _ = _run([*argv, "--out", str(tmp_path / "c"), "--icp-iterations", "0"])
    assert code == 0 and icps[2].iterations == 0
    metrics = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert metrics["ALL"]["n"] == 3 and metrics["ALL"]["add_s_lt_2cm"] > 60
    # eroded masks and another point sample: other estimates of the same objects
    code, _ = _run([*argv, "--out", str(tmp_path / "d"), "--mask-adjust", "-3", "--seed", "4"])
    assert code == 0

    def distances(run):
        rows = json.loads((tmp_path / run / "records.json").read_text())["instances"]
        return [(r["frame"], r["class_id"], r["add"]) for r in rows]

    assert len(distances("d")) == 3 and distances("d") != distances("a")
    assert [r[:2] for r in distances("d")] == [r[:2] for r in distances("a")]
