"""ycb-tools synth with YCB-Video's textured models (--textures, --appearance) and the realism
options (xtion depth, camera effects, highlights, imperfect labels, distractors, walls)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from ycb_tools import YCBFormatError, registry
from ycb_tools.reader import YCBVideo
from ycb_tools.realism import band_masks
from ycb_tools.synth import SynthConfig, synthesize, ycb_sources
from ycb_tools.textures import textured_sources

pytest.importorskip("ycb_tools.render")

CLASSES = ("003_cracker_box", "011_banana", "025_mug", "061_foam_brick")
FRAMES = 4


@pytest.fixture(scope="module")
def sources(shared_data: Path):
    models = shared_data / "ycbv_textures" / "models"
    points = shared_data / "ycbv_mini" / "models"
    if not models.is_dir() or not points.is_dir():
        pytest.skip(f"textured YCB-Video models not found at {models}")
    textured = {s.name: s for s in textured_sources(models, CLASSES, points)}
    return [textured[name] for name in CLASSES]


def _run(root: Path, sources, workers: int = 1, **kw) -> Path:
    cfg = SynthConfig(frames=FRAMES, seed=4, objects_per_frame=(2, 3), test_fraction=0.25, **kw)
    synthesize(root, cfg, sources, workers=workers)
    return root


def _digest(root: Path, suffix: str = "") -> dict[str, str]:
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob(f"*{suffix}"))
        if p.is_file() and p.parent.name == "data_syn"
    }


@pytest.fixture(scope="module")
def runs(tmp_path_factory, sources, renderer_available) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("appearance")
    return {
        "real": _run(base / "real", sources, appearance="real"),
        "random": _run(base / "random", sources, appearance="random"),
        "mixed0": _run(base / "mixed0", sources, appearance="mixed", real_share=0.0),
        "mixed1": _run(base / "mixed1", sources, appearance="mixed", real_share=1.0),
        "mixed": _run(base / "mixed", sources, appearance="mixed", real_share=0.5),
    }


def _mean_colours(root: Path) -> dict[int, list[np.ndarray]]:
    ds = YCBVideo(root)
    colours: dict[int, list[np.ndarray]] = {}
    for name in ds.frame_names():
        f = ds.frame(name)
        for c in f.poses:
            colours.setdefault(c, []).append(f.rgb[f.label == c].mean(0))
    return colours


def test_real_appearance_gives_each_object_its_own_colours(runs):
    mug, banana = registry.class_id("025_mug"), registry.class_id("011_banana")
    real = _mean_colours(runs["real"])
    for c, expect in ((mug, 0), (banana, None)):  # the mug is red; the banana yellow
        for rgb in real[c]:
            if expect == 0:
                assert rgb[0] > 1.5 * rgb[1] and rgb[0] > 1.5 * rgb[2]
            else:
                assert rgb[0] > 1.5 * rgb[2] and rgb[1] > 1.5 * rgb[2]
    random = _mean_colours(runs["random"])
    spread = {k: np.std([v / v.sum() for v in vs], axis=0).max() for k, vs in random.items()}
    assert max(spread.values()) > 0.05  # random colours change from frame to frame


def test_the_appearance_changes_only_the_colour_image(runs):
    real, random = _digest(runs["real"]), _digest(runs["random"])
    for name in real:
        same = not name.endswith("-color.png")
        assert (real[name] == random[name]) == same, name


def test_mixed_shares_0_and_1_are_random_and_real(runs):
    assert _digest(runs["mixed0"]) == _digest(runs["random"])
    assert _digest(runs["mixed1"]) == _digest(runs["real"])
    mixed = _digest(runs["mixed"], "-color.png")
    assert mixed != _digest(runs["real"], "-color.png")
    assert mixed != _digest(runs["random"], "-color.png")


def test_textured_frames_are_the_same_with_workers(runs, sources, tmp_path: Path):
    again = _run(tmp_path / "w2", sources, workers=2, appearance="real")
    assert _digest(again) == _digest(runs["real"])


def test_textured_runs_resume(runs, sources, tmp_path: Path):
    root = tmp_path / "resumed"
    _run(root, sources, appearance="mixed", real_share=0.5)
    (root / "data_syn" / "000002-meta.mat").unlink()
    (root / "data_syn" / "000002-color.png").unlink()
    result = synthesize(
        root,
        SynthConfig(frames=FRAMES, seed=4, objects_per_frame=(2, 3), test_fraction=0.25,
                    appearance="mixed", real_share=0.5),
        sources,
    )  # fmt: skip
    assert result.written == 1 and _digest(root) == _digest(runs["mixed"])


def test_textured_datasets_pass_the_check(runs):
    from ycb_tools.check import check_dataset

    for name in ("real", "mixed"):
        report = check_dataset(runs[name])
        assert report.ok and report.frames == FRAMES, report.problems


def test_synth_json_records_the_textured_objects(runs):
    record = json.loads((runs["real"] / "synth.json").read_text())
    assert record["textured"] == sorted(CLASSES)
    assert record["config"]["appearance"] == "real"


def test_resuming_with_untextured_meshes_is_refused(runs):
    with pytest.raises(YCBFormatError, match="other settings"):
        cfg = SynthConfig(frames=FRAMES, seed=4, objects_per_frame=(2, 3), test_fraction=0.25,
                          appearance="real")  # fmt: skip
        synthesize(runs["real"], cfg, ycb_sources(CLASSES))


def test_points_xyz_come_from_the_textured_meshes(runs, sources):
    """The written model points lie on YCB-Video's points (as close as two samples of one
    surface: about their spacing, both ways)."""
    from scipy.spatial import cKDTree

    ds = YCBVideo(runs["real"])
    for s in sources:
        written = ds.model_points(registry.class_id(s.name))
        real = np.loadtxt(s.points)
        spacing = np.median(cKDTree(real).query(real, k=2)[0][:, 1])
        assert np.median(cKDTree(real).query(written)[0]) < 1.6 * spacing
        assert np.median(cKDTree(written).query(real)[0]) < 1.6 * spacing


# ------------------------------------------------------------------ realism options


@pytest.fixture(scope="module")
def realism_runs(tmp_path_factory, sources, renderer_available) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("realism")
    sensor = {"sensor_noise": True, "depth_model": "xtion", "camera_effects": True,
              "mask_noise": True, "specular": 0.5}  # fmt: skip
    return {
        "plain": _run(base / "plain", sources, appearance="real", layout="video"),
        "sensor": _run(base / "sensor", sources, appearance="real", layout="video", **sensor),
        "clutter": _run(
            base / "clutter",
            sources,
            appearance="real",
            layout="video",
            distractors=6,
            walls=True,
            shadows=True,
        ),
    }


def _frames(root: Path):
    ds = YCBVideo(root)
    return [ds.frame(n) for n in ds.frame_names()]


def test_sensor_options_keep_the_scenes(realism_runs):
    for a, b in zip(_frames(realism_runs["plain"]), _frames(realism_runs["sensor"]), strict=True):
        assert a.poses.keys() == b.poses.keys()
        for c in a.poses:
            assert np.allclose(a.poses[c], b.poses[c])
        assert (a.rgb != b.rgb).mean() > 0.3
        assert (a.label != b.label).any() and (a.label != b.label).mean() < 0.05
        assert (b.depth == 0).mean() > (a.depth == 0).mean() + 0.005
        mm = b.depth[b.depth > 0] * 1000
        assert np.abs(mm - np.round(mm)).max() < 0.02  # millimetre steps (0.1 mm PNG units)


def _background_above_table(frame) -> float:
    """Share of background pixels with depth that lie more than 1 cm above the table."""
    from ycb_tools.camera import backproject

    rows, cols = np.nonzero((frame.label == 0) & (frame.depth > 0))
    cam = backproject(frame.depth, frame.K, rows, cols)
    T = np.vstack([frame.camera_pose, [0, 0, 0, 1]])
    world = (cam - T[:3, 3]) @ T[:3, :3]
    return float((world[:, 2] > 0.01).mean())


def test_distractors_and_walls_stand_above_the_table(realism_runs):
    plain = [_background_above_table(f) for f in _frames(realism_runs["plain"])]
    clutter = [_background_above_table(f) for f in _frames(realism_runs["clutter"])]
    assert max(plain) < 0.001
    assert max(clutter) > 0.02
    labels = {int(c) for f in _frames(realism_runs["clutter"]) for c in np.unique(f.label)}
    assert labels <= {0, *(registry.class_id(n) for n in CLASSES)}


def test_realism_options_are_recorded(realism_runs):
    cfg = json.loads((realism_runs["sensor"] / "synth.json").read_text())["config"]
    assert cfg["depth_model"] == "xtion" and cfg["camera_effects"] and cfg["mask_noise"]
    cfg = json.loads((realism_runs["clutter"] / "synth.json").read_text())["config"]
    assert cfg["shadows"] and cfg["walls"] and cfg["distractors"] == 6


def test_xtion_renders_lose_the_depth_of_black_parts(
    shared_data: Path, renderer_available, tmp_path
):
    """The large marker's black cap has no depth in YCB-Video's real frames (about 0.3 of its
    mask's interior against 0.01-0.08 for the boxes, ``ycb-tools realism``); the Xtion model
    renders it so, from the unlit pass of the scene, while the light cracker box keeps its
    depth."""
    models, points = shared_data / "ycbv_textures" / "models", shared_data / "ycbv_mini" / "models"
    if not models.is_dir() or not points.is_dir():
        pytest.skip(f"textured YCB-Video models not found at {models}")
    names = ("040_large_marker", "003_cracker_box")
    textured = {s.name: s for s in textured_sources(models, names, points)}
    cfg = SynthConfig(frames=6, seed=5, objects_per_frame=(2, 2), sensor_noise=True,
                      depth_model="xtion", appearance="real")  # fmt: skip
    synthesize(tmp_path, cfg, [textured[n] for n in names], workers=1)
    holes = {n: [] for n in names}
    for frame in _frames(tmp_path):
        for n in names:
            c = registry.class_id(n)
            if c in frame.poses:
                interior = band_masks(frame.label == c)[0]
                if interior.sum() > 50:
                    holes[n].append((frame.depth[interior] == 0).mean())
    assert len(holes["040_large_marker"]) >= 3 and len(holes["003_cracker_box"]) >= 3
    assert np.mean(holes["040_large_marker"]) > 0.15
    assert np.mean(holes["003_cracker_box"]) < 0.08
