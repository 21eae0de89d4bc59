"""ycb-tools synth: frames that pass the checks, deterministic, resumable, with clear errors."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh

from ycb_tools import YCBFormatError, registry
from ycb_tools.check import check_dataset
from ycb_tools.cli import main
from ycb_tools.meshes import load_model_mesh
from ycb_tools.reader import YCBVideo
from ycb_tools.reprojection import agreement, ray_depth
from ycb_tools.scene import scene_object
from ycb_tools.synth import (
    SynthConfig,
    appearance_rng,
    class_color,
    folder_meshes,
    object_colors,
    random_lighting,
    synthesize,
    vertex_colors,
    ycb_meshes,
)

render = pytest.importorskip("ycb_tools.render")

CLASSES = ("003_cracker_box", "005_tomato_soup_can", "024_bowl", "025_mug", "061_foam_brick")
QUANTUM = 1.0 / registry.DEPTH_FACTOR  # 0.1 mm


@pytest.fixture(scope="module")
def meshes():
    return ycb_meshes(CLASSES)


@pytest.fixture(scope="module")
def renderer_available():
    try:
        render.Renderer(32, 32).release()
    except render.RendererUnavailable as e:
        pytest.skip(str(e))


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, meshes, renderer_available) -> Path:
    out = tmp_path_factory.mktemp("synth") / "ds"
    result = synthesize(out, SynthConfig(frames=6, seed=3, test_fraction=0.34), meshes)
    assert result.written == 6 and result.kept == 0 and result.train + result.test == 6
    return out


@pytest.fixture(scope="module")
def fixed_dataset(tmp_path_factory, meshes, renderer_available) -> Path:
    """The scenes of ``dataset`` with one colour per class."""
    out = tmp_path_factory.mktemp("synth_fixed") / "ds"
    cfg = SynthConfig(frames=6, seed=3, test_fraction=0.34, fixed_colours=True)
    synthesize(out, cfg, meshes)
    return out


def _digest(root: Path) -> dict[str, str]:
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def test_layout_and_check(dataset: Path):
    report = check_dataset(dataset)
    assert report.ok, report.problems
    assert report.frames == 6 and report.good_frames == 6
    ds = YCBVideo(dataset)
    train, test = ds.image_set("train"), ds.image_set("test")
    assert sorted(train + test) == [f"data_syn/{i:06d}" for i in range(6)]
    assert ds.class_names == registry.CLASS_NAMES
    for name in train + test:
        frame = ds.frame(name)
        assert frame.rgb.shape == (480, 640, 3) and 3 <= len(frame.class_ids) <= 5
        assert set(frame.class_ids) <= {registry.class_id(n) for n in CLASSES}
        np.testing.assert_allclose(frame.K, registry.DEFAULT_CAMERA.K)
        for c in frame.class_ids:
            assert frame.mask(c).sum() >= 100
    points = ds.model_points(registry.class_id("024_bowl"))
    assert points.shape == (2620, 3)


def test_frames_pass_the_reprojection_check(dataset: Path):
    """Mask explained by the projected model; depth equal to the posed mesh within the 16-bit
    quantisation at the object's (unoccluded, visible) pixels."""
    ds = YCBVideo(dataset)
    for name in ds.image_set("train") + ds.image_set("test"):
        frame = ds.frame(name)
        for c in frame.class_ids:
            mesh = load_model_mesh(c)
            result = agreement(frame, c, mesh, max_depth_pixels=200)
            assert result.inside_fraction >= 0.95
            R, t = frame.R(c), frame.t(c)
            posed = trimesh.Trimesh(mesh.vertices @ R.T + t, mesh.faces, process=False)
            rows, cols = np.nonzero(frame.mask(c))
            pick = np.random.default_rng(0).choice(len(rows), min(200, len(rows)), replace=False)
            z = ray_depth(posed, rows[pick], cols[pick], frame.K)
            error = np.abs(frame.depth[rows[pick], cols[pick]] - z)
            assert np.mean(error <= QUANTUM / 2 + 2e-5) >= 0.98, (name, c, np.nanmax(error))


def test_visible_fraction_and_depth_range(dataset: Path):
    ds = YCBVideo(dataset)
    frame = ds.frame("data_syn/000000")
    depth = frame.depth[frame.label > 0]
    assert depth.min() > 0.3 and depth.max() < 1.6  # camera 0.5-1.3 m from the table
    assert (frame.depth[frame.label == 0] > 0).mean() > 0.3  # the table has depth


def test_same_seed_same_bytes_with_workers(dataset: Path, meshes, tmp_path: Path):
    out = tmp_path / "again"
    synthesize(out, SynthConfig(frames=6, seed=3, test_fraction=0.34), meshes, workers=2)
    assert _digest(out) == _digest(dataset)


def test_resume_keeps_complete_frames(dataset: Path, meshes, tmp_path: Path):
    out = tmp_path / "resumed"
    shutil.copytree(dataset, out)
    shutil.rmtree(out / "image_sets")
    for suffix in ("-meta.mat", "-color.png"):
        (out / f"data_syn/000002{suffix}").unlink()  # a half-written frame
    (out / "data_syn" / ".000004-depth.png.abc.tmp").write_bytes(b"partial")
    kept = out / "data_syn/000001-color.png"
    before = kept.stat().st_mtime_ns
    result = synthesize(out, SynthConfig(frames=6, seed=3, test_fraction=0.34), meshes)
    assert result.written == 1 and result.kept == 5
    assert kept.stat().st_mtime_ns == before
    assert _digest(out) == _digest(dataset)
    with pytest.raises(YCBFormatError, match="other settings"):
        synthesize(out, SynthConfig(frames=6, seed=4), meshes)


def test_holdout_objects_and_video_layout(meshes, tmp_path: Path, renderer_available):
    cfg = SynthConfig(
        frames=6,
        seed=1,
        layout="video",
        frames_per_video=4,
        test_fraction=0.5,
        holdout_objects=("024_bowl",),
    )
    synthesize(tmp_path, cfg, meshes)
    ds = YCBVideo(tmp_path)
    bowl = registry.class_id("024_bowl")
    train, test = ds.image_set("train"), ds.image_set("test")
    assert train and test
    assert all(bowl not in ds.frame(n).class_ids for n in train)
    assert all(bowl in ds.frame(n).class_ids for n in test)
    frame = ds.frame("0001/000001")  # frame 4: video 1, first frame
    assert frame.camera_pose is not None and set(frame.boxes) == set(frame.class_ids)
    assert check_dataset(tmp_path).ok


def test_own_meshes(tmp_path: Path, renderer_available):
    folder = tmp_path / "meshes"
    folder.mkdir()
    trimesh.creation.box((0.08, 0.05, 0.12)).export(folder / "box.stl")
    trimesh.creation.cylinder(0.03, 0.1).export(folder / "can.ply")
    out = tmp_path / "ds"
    argv = ["synth", "--out", str(out), "--frames", "2", "--meshes", str(folder)]
    assert main([*argv, "--objects", "2", "2"]) == 0
    ds = YCBVideo(out)
    assert ds.class_names == ("box", "can")
    assert ds.frame("data_syn/000000").class_ids == (1, 2)
    assert check_dataset(out).ok


@pytest.mark.parametrize(
    ("name", "content", "problem"),
    [
        ("empty.stl", b"", "empty file"),
        ("notes.txt", b"hello", "not a mesh file"),
        ("junk.stl", b"solid junk\nendsolid\n", "not a triangle mesh"),
    ],
)
def test_bad_mesh_files(tmp_path: Path, name: str, content: bytes, problem: str):
    (tmp_path / name).write_bytes(content)
    with pytest.raises(YCBFormatError, match=problem) as info:
        folder_meshes(tmp_path)
    assert name in str(info.value)


def test_flat_mesh_and_bad_arguments(tmp_path: Path, capsys):
    flat = trimesh.Trimesh(
        [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]], [[0, 1, 2], [1, 3, 2]]
    )
    folder = tmp_path / "flat"
    folder.mkdir()
    flat.export(folder / "sheet.stl")
    with pytest.raises(YCBFormatError, match="no volume"):
        folder_meshes(folder)
    with pytest.raises(ValueError, match="frames must be at least 1"):
        SynthConfig(frames=0)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["synth", "--out", str(blocker / "ds"), "--frames", "1"]) == 2
    err = capsys.readouterr().err
    assert "not writable" in err and "Traceback" not in err
    assert main(["synth", "--out", str(tmp_path / "x"), "--frames", "0"]) == 2
    assert "frames must be at least 1" in capsys.readouterr().err
    assert main(["synth", "--out", str(tmp_path / "y"), "--meshes", str(folder)]) == 2
    assert "no volume" in capsys.readouterr().err
    assert not (tmp_path / "x").exists() and not (tmp_path / "y" / "image_sets").exists()


def test_synth_json_records_the_config(dataset: Path):
    record = json.loads((dataset / "synth.json").read_text())
    assert record["config"]["seed"] == 3 and record["classes"] == sorted(CLASSES)


def test_every_object_shows_its_share(dataset: Path, meshes):
    """Re-render each object alone: what the frame shows of it is at least 10 % of that."""
    from ycb_tools.synth import silhouette_pixels

    ds = YCBVideo(dataset)
    with render.Renderer(640, 480) as renderer:
        for name in ds.image_set("train") + ds.image_set("test"):
            frame = ds.frame(name)
            for c in frame.class_ids:
                mesh = meshes[registry.class_name(c)]
                renderer.add_mesh(c, mesh.vertices, mesh.faces, np.ones((len(mesh.vertices), 3)))
                pose = np.vstack([frame.poses[c], [0, 0, 0, 1]])
                hull = np.asarray(mesh.convex_hull.vertices)
                full = silhouette_pixels(renderer, frame.K, (640, 480), c, pose, hull)
                assert frame.mask(c).sum() >= 0.1 * full > 0


def test_sensor_noise_model():
    from ycb_tools.synth import add_sensor_noise

    K = registry.DEFAULT_CAMERA.K
    depth = np.full((480, 640), 1.0, np.float32)
    depth[:, 320:] = 1.3  # a 30 cm step: an edge
    depth[:40] = 0.0  # missing stays missing
    noisy = add_sensor_noise(depth, K, np.random.default_rng(0))
    flat = (noisy[100:400, 50:250] > 0) & (depth[100:400, 50:250] > 0)
    diff = (noisy[100:400, 50:250] - depth[100:400, 50:250])[flat]
    assert abs(diff.std() - (0.0012 + 0.0019 * 0.36)) < 2e-4  # sigma(1 m) = 1.88 mm
    assert (noisy[:40] == 0).all()
    edge_holes = (noisy[100:400, 318:322] == 0).mean()
    assert edge_holes > 0.3 and (noisy[100:400, 50:250] == 0).mean() < 0.02


def test_failed_run_leaves_no_complete_looking_dataset(meshes, tmp_path: Path, capsys):
    cfg = SynthConfig(frames=2, objects_per_frame=(5, 5), min_visible_fraction=0.99, max_attempts=2)
    with pytest.raises(RuntimeError, match="no scene with every object"):
        synthesize(tmp_path, cfg, meshes)
    assert not (tmp_path / "image_sets").exists() and not (tmp_path / "synth.json").exists()
    assert not list(tmp_path.rglob("*-meta.mat"))


# ---------------------------------------------------------------------------- appearance


def _chromaticities(root: Path) -> dict[int, np.ndarray]:
    """Class id -> (frames showing it, 3) median rgb / (r + g + b) of its pixels (not changed
    by shading under white light)."""
    ds = YCBVideo(root)
    out: dict[int, list[np.ndarray]] = {}
    for name in sorted(ds.image_set("train") + ds.image_set("test")):
        frame = ds.frame(name)
        for c in frame.class_ids:
            rgb = frame.rgb[frame.mask(c)].astype(np.float64) + 1
            out.setdefault(c, []).append(np.median(rgb / rgb.sum(1, keepdims=True), axis=0))
    return {c: np.array(v) for c, v in out.items()}


def test_colours_differ_between_frames_by_default(dataset: Path):
    chroma = _chromaticities(dataset)
    shown_twice = {c: v for c, v in chroma.items() if len(v) >= 2}
    assert len(shown_twice) == len(CLASSES)
    for c, v in shown_twice.items():
        assert np.ptp(v, axis=0).max() > 0.1, (c, v)


def test_fixed_colours_keep_the_class_colour(fixed_dataset: Path):
    for c, v in _chromaticities(fixed_dataset).items():
        assert len(v) >= 2 and np.ptp(v, axis=0).max() < 0.01, (c, v)
        expected = class_color(c) * 255 + 1
        np.testing.assert_allclose(v[0], expected / expected.sum(), atol=0.01)


def test_appearance_changes_only_the_colour_images(dataset: Path, fixed_dataset: Path):
    """Same seed: the same scenes (depth, labels, poses, lists, models) in both modes."""
    random, fixed = _digest(dataset), _digest(fixed_dataset)
    assert random.keys() == fixed.keys()
    colour = {k for k in random if k.endswith("-color.png")}
    assert len(colour) == 6
    assert all(random[k] != fixed[k] for k in colour)
    same = [k for k in random if k not in colour and k != "synth.json"]
    assert len(same) > 20 and all(random[k] == fixed[k] for k in same)
    assert json.loads((fixed_dataset / "synth.json").read_text())["config"]["fixed_colours"]


def test_object_colors_per_instance_per_frame(meshes):
    obj = scene_object("024_bowl", registry.class_id("024_bowl"), meshes["024_bowl"])
    n = len(obj.mesh.vertices)
    cfg = SynthConfig(seed=3)
    colours = [object_colors(cfg, i, obj) for i in range(8)]
    for c in colours:
        assert c.shape == (n, 3) and 0 <= c.min() and c.max() <= 1
        assert c.std(0).max() > 0.02  # a texture, not one colour
    means = np.array([c.mean(0) for c in colours])
    assert np.abs(means[0] - means[1]).max() > 0.05
    assert means.std(0).min() > 0.1
    # determined by (seed, frame, class): the same again, other with another seed
    np.testing.assert_array_equal(object_colors(cfg, 1, obj), colours[1])
    other = object_colors(SynthConfig(seed=4), 1, obj)
    assert np.abs(other.mean(0) - means[1]).max() > 0.01
    fixed = SynthConfig(seed=3, fixed_colours=True)
    class_colours = vertex_colors(obj.class_id, n)
    np.testing.assert_array_equal(object_colors(fixed, 0, obj), class_colours)
    np.testing.assert_array_equal(object_colors(fixed, 5, obj), class_colours)


def test_random_lighting():
    cfg = SynthConfig(seed=3)
    lights = [random_lighting(appearance_rng(cfg, i, 0)) for i in range(200)]
    directions = np.array([light.direction for light in lights])
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0)
    cos = -directions[:, 2]  # of the angle to the optical axis, towards the camera
    assert cos.min() >= np.cos(np.deg2rad(70)) - 1e-12
    assert cos.min() < np.cos(np.deg2rad(60)) and cos.max() > 0.99  # the old range: 0.66-1
    ambient = np.array([light.ambient for light in lights])
    assert 0.15 <= ambient.min() < 0.2 and 0.55 < ambient.max() <= 0.6
    colour = np.array([light.color for light in lights])
    assert (colour.max(1) >= 0.75 - 1e-12).all() and (colour <= 1).all()
    assert (colour.min(1) / colour.max(1)).min() < 0.85  # tinted
    again = random_lighting(appearance_rng(cfg, 7, 0))
    np.testing.assert_array_equal(again.direction, lights[7].direction)
    assert again.ambient == lights[7].ambient


def test_fixed_colours_flag(monkeypatch, tmp_path: Path):
    from ycb_tools import synth
    from ycb_tools.cli import build_parser

    argv = ["synth", "--out", str(tmp_path / "ds")]
    assert build_parser().parse_args([*argv, "--fixed-colours"]).fixed_colours is True
    assert build_parser().parse_args(argv).fixed_colours is False
    seen = []

    def fake(out, cfg, meshes, workers, progress):
        seen.append(cfg)
        return synth.SynthResult(Path(out), cfg.frames, 0, cfg.frames, cfg.frames, 0)

    monkeypatch.setattr(synth, "synthesize", fake)
    assert main([*argv, "--frames", "1", "--classes", "024_bowl", "--fixed-colours"]) == 0
    assert main([*argv, "--frames", "1", "--classes", "024_bowl"]) == 0
    assert [cfg.fixed_colours for cfg in seen] == [True, False]


def test_resume_dataset_from_before_fixed_colours(fixed_dataset: Path, meshes, tmp_path: Path):
    """A synth.json without the option is a dataset in class colours."""
    out = tmp_path / "old"
    shutil.copytree(fixed_dataset, out)
    record = json.loads((out / "synth.json").read_text())
    del record["config"]["fixed_colours"]
    (out / "synth.json").write_text(json.dumps(record))
    cfg = SynthConfig(frames=6, seed=3, test_fraction=0.34)
    with pytest.raises(YCBFormatError, match="other settings"):
        synthesize(out, cfg, meshes)
    result = synthesize(out, SynthConfig(**{**vars(cfg), "fixed_colours": True}), meshes)
    assert result.kept == 6 and result.written == 0
    assert _digest(out) == _digest(fixed_dataset)
