"""ycb_tools.synth: checked, deterministic, resumable frames and their appearance."""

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
from ycb_tools.frame import Frame
from ycb_tools.meshes import load_model_mesh
from ycb_tools.reader import YCBVideo
from ycb_tools.reprojection import agreement, ray_depth
from ycb_tools.scene import scene_object
from ycb_tools.synth import (
    SynthConfig,
    appearance_rng,
    class_color,
    folder_meshes,
    frame_name,
    object_colors,
    random_lighting,
    synthesize,
    vertex_colors,
    ycb_meshes,
)

render = pytest.importorskip("ycb_tools.render")

CLASSES = ("003_cracker_box", "005_tomato_soup_can", "024_bowl", "025_mug", "061_foam_brick")
QUANTUM = 1.0 / registry.DEPTH_FACTOR  # 0.1 mm
FRAMES = [f"data_syn/{i:06d}" for i in range(6)]
"""The frames of ``dataset`` (6 frames, seed 3)."""


@pytest.fixture(scope="module")
def meshes():
    return ycb_meshes(CLASSES)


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


@pytest.fixture(scope="module")
def frames(dataset: Path) -> dict[str, Frame]:
    """Every frame of ``dataset``, read once."""
    ds = YCBVideo(dataset)
    return {name: ds.frame(name) for name in ds.image_set("train") + ds.image_set("test")}


def _digest(root: Path) -> dict[str, str]:
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


# ---------------------------------------------------------------------------- layout


def test_dataset_passes_the_check(dataset: Path):
    report = check_dataset(dataset)
    assert report.ok, report.problems
    assert report.frames == 6 and report.good_frames == 6


def test_train_and_test_lists_hold_every_frame(dataset: Path):
    ds = YCBVideo(dataset)
    assert sorted(ds.image_set("train") + ds.image_set("test")) == FRAMES


def test_class_names_are_the_registrys(dataset: Path):
    assert YCBVideo(dataset).class_names == registry.CLASS_NAMES


def test_frames_show_3_to_5_of_the_classes(frames: dict[str, Frame]):
    for frame in frames.values():
        assert frame.rgb.shape == (480, 640, 3) and 3 <= len(frame.class_ids) <= 5
        assert set(frame.class_ids) <= {registry.class_id(n) for n in CLASSES}


def test_frames_have_the_default_camera(frames: dict[str, Frame]):
    for frame in frames.values():
        np.testing.assert_allclose(frame.K, registry.DEFAULT_CAMERA.K)


def test_every_object_shows_100_pixels(frames: dict[str, Frame]):
    for frame in frames.values():
        for c in frame.class_ids:
            assert frame.mask(c).sum() >= 100


def test_model_points_are_written(dataset: Path):
    points = YCBVideo(dataset).model_points(registry.class_id("024_bowl"))
    assert points.shape == (2620, 3)


@pytest.mark.parametrize("name", FRAMES)
def test_frames_pass_the_reprojection_check(frames: dict[str, Frame], name: str):
    """Mask explained by the projected model; depth equal to the posed mesh within the 16-bit
    quantisation at the object's (unoccluded, visible) pixels."""
    frame = frames[name]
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


def test_object_depth_is_in_the_camera_range(frames: dict[str, Frame]):
    frame = frames["data_syn/000000"]
    depth = frame.depth[frame.label > 0]
    assert depth.min() > 0.3 and depth.max() < 1.6  # camera 0.5-1.3 m from the table


def test_the_table_has_depth(frames: dict[str, Frame]):
    frame = frames["data_syn/000000"]
    assert (frame.depth[frame.label == 0] > 0).mean() > 0.3


def test_synth_json_records_the_config(dataset: Path):
    record = json.loads((dataset / "synth.json").read_text())
    assert record["config"]["seed"] == 3 and record["classes"] == sorted(CLASSES)


def test_every_object_shows_its_share(frames: dict[str, Frame], meshes):
    """Re-render each object alone: what the frame shows of it is at least 10 % of that."""
    from ycb_tools.synth import silhouette_pixels

    with render.Renderer(640, 480) as renderer:
        for frame in frames.values():
            for c in frame.class_ids:
                mesh = meshes[registry.class_name(c)]
                renderer.add_mesh(c, mesh.vertices, mesh.faces, np.ones((len(mesh.vertices), 3)))
                pose = np.vstack([frame.poses[c], [0, 0, 0, 1]])
                hull = np.asarray(mesh.convex_hull.vertices)
                full = silhouette_pixels(renderer, frame.K, (640, 480), c, pose, hull)
                assert frame.mask(c).sum() >= 0.1 * full > 0


@pytest.mark.parametrize(
    ("layout", "index", "name"),
    [
        ("syn", 4, "data_syn/000004"),
        ("video", 4, "data/0001/000001"),
        ("video", 7, "data/0001/000004"),
    ],
)
def test_frame_names_of_the_layouts(layout: str, index: int, name: str):
    assert frame_name(SynthConfig(layout=layout, frames_per_video=4), index) == name


# ---------------------------------------------------------------------------- determinism


def test_same_seed_same_bytes_with_workers(dataset: Path, meshes, tmp_path: Path):
    out = tmp_path / "again"
    synthesize(out, SynthConfig(frames=6, seed=3, test_fraction=0.34), meshes, workers=2)
    assert _digest(out) == _digest(dataset)


@pytest.fixture(scope="module")
def resumed(dataset: Path, meshes, tmp_path_factory) -> dict:
    """``dataset`` with a half-written frame 2, a stale temporary of frame 4 and no lists,
    resumed: the result, the output and frame 1's colour image mtime before and after."""
    out = tmp_path_factory.mktemp("resumed") / "ds"
    shutil.copytree(dataset, out)
    shutil.rmtree(out / "image_sets")
    for suffix in ("-meta.mat", "-color.png"):
        (out / f"data_syn/000002{suffix}").unlink()  # a half-written frame
    (out / "data_syn" / ".000004-depth.png.abc.tmp").write_bytes(b"partial")
    kept = out / "data_syn/000001-color.png"
    before = kept.stat().st_mtime_ns
    result = synthesize(out, SynthConfig(frames=6, seed=3, test_fraction=0.34), meshes)
    return {"out": out, "result": result, "before": before, "after": kept.stat().st_mtime_ns}


def test_resume_writes_only_the_incomplete_frame(resumed: dict):
    assert resumed["result"].written == 1 and resumed["result"].kept == 5


def test_resume_leaves_complete_frames_untouched(resumed: dict):
    assert resumed["after"] == resumed["before"]


def test_resume_gives_the_bytes_of_a_fresh_run(resumed: dict, dataset: Path):
    assert _digest(resumed["out"]) == _digest(dataset)


def test_resume_with_other_settings_is_refused(resumed: dict, meshes):
    with pytest.raises(YCBFormatError, match="other settings"):
        synthesize(resumed["out"], SynthConfig(frames=6, seed=4), meshes)


# ---------------------------------------------------------------------------- holdout, video


@pytest.fixture(scope="module")
def holdout(meshes, tmp_path_factory, renderer_available) -> Path:
    """6 frames in videos of 4, half of them test, the bowl only in test frames."""
    root = tmp_path_factory.mktemp("holdout")
    cfg = SynthConfig(
        frames=6,
        seed=1,
        layout="video",
        frames_per_video=4,
        test_fraction=0.5,
        holdout_objects=("024_bowl",),
    )
    synthesize(root, cfg, meshes)
    return root


def test_holdout_split_has_train_and_test_frames(holdout: Path):
    ds = YCBVideo(holdout)
    assert ds.image_set("train") and ds.image_set("test")


def test_holdout_object_is_in_no_train_frame(holdout: Path):
    ds = YCBVideo(holdout)
    bowl = registry.class_id("024_bowl")
    assert all(bowl not in ds.frame(n).class_ids for n in ds.image_set("train"))


def test_holdout_object_is_in_every_test_frame(holdout: Path):
    ds = YCBVideo(holdout)
    bowl = registry.class_id("024_bowl")
    assert all(bowl in ds.frame(n).class_ids for n in ds.image_set("test"))


def test_video_frames_have_camera_pose_and_boxes(holdout: Path):
    frame = YCBVideo(holdout).frame("0001/000001")  # frame 4: video 1, first frame
    assert frame.camera_pose is not None and set(frame.boxes) == set(frame.class_ids)


def test_video_layout_passes_the_check(holdout: Path):
    assert check_dataset(holdout).ok


# ---------------------------------------------------------------------------- bad input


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


def test_flat_mesh_has_no_volume(flat_mesh_folder: Path):
    with pytest.raises(YCBFormatError, match="no volume") as info:
        folder_meshes(flat_mesh_folder)
    assert "sheet.stl" in str(info.value)


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"frames": 0}, "frames must be at least 1"),
        ({"objects_per_frame": (3, 2)}, "objects_per_frame must be 1 <= min <= max, got 3, 2"),
        ({"min_visible_fraction": 1.0}, r"min_visible_fraction must be in \[0, 1\)"),
        ({"elevation_deg": (20, 90)}, "bad elevation range"),
        ({"camera": "kinect"}, r"camera must be one of \['asus-uw', 'asus-cmu'\]"),
        ({"width": 8}, "width and height must be >= 16 pixels"),
        ({"layout": "grid"}, "layout must be 'syn' or 'video': grid"),
        ({"test_fraction": 1.0}, r"test_fraction must be in \[0, 1\)"),
    ],
)
def test_bad_config(values: dict, message: str):
    with pytest.raises(ValueError, match=message) as info:
        SynthConfig(**values)
    assert "\n" not in str(info.value)


def test_config_K_scales_with_the_image_size():
    K = SynthConfig(width=320, height=240).K
    np.testing.assert_allclose(K[:2], registry.DEFAULT_CAMERA.K[:2] / 2)
    np.testing.assert_array_equal(K[2], [0, 0, 1])


@pytest.fixture(scope="module")
def failed_run(meshes, tmp_path_factory, renderer_available) -> tuple[Path, Exception]:
    """A run that cannot place its objects: (its output folder, the error)."""
    out = tmp_path_factory.mktemp("failed")
    cfg = SynthConfig(frames=2, objects_per_frame=(5, 5), min_visible_fraction=0.99, max_attempts=2)
    with pytest.raises(RuntimeError) as info:
        synthesize(out, cfg, meshes)
    return out, info.value


def test_failed_run_says_why(failed_run: tuple[Path, Exception]):
    assert "no scene with every object" in str(failed_run[1])


def test_failed_run_writes_no_lists_or_record(failed_run: tuple[Path, Exception]):
    out = failed_run[0]
    assert not (out / "image_sets").exists() and not (out / "synth.json").exists()


def test_failed_run_leaves_no_complete_looking_frame(failed_run: tuple[Path, Exception]):
    assert not list(failed_run[0].rglob("*-meta.mat"))


# ---------------------------------------------------------------------------- sensor noise


@pytest.fixture(scope="module")
def noisy() -> tuple[np.ndarray, np.ndarray]:
    """(depth, noisy depth): 1 m left, 1.3 m right (a 30 cm step), the top 40 rows missing."""
    from ycb_tools.synth import add_sensor_noise

    depth = np.full((480, 640), 1.0, np.float32)
    depth[:, 320:] = 1.3  # a 30 cm step: an edge
    depth[:40] = 0.0  # missing stays missing
    return depth, add_sensor_noise(depth, registry.DEFAULT_CAMERA.K, np.random.default_rng(0))


def test_sensor_noise_sigma_at_1_m(noisy: tuple[np.ndarray, np.ndarray]):
    depth, out = noisy
    flat = (out[100:400, 50:250] > 0) & (depth[100:400, 50:250] > 0)
    diff = (out[100:400, 50:250] - depth[100:400, 50:250])[flat]
    assert abs(diff.std() - (0.0012 + 0.0019 * 0.36)) < 2e-4  # sigma(1 m) = 1.88 mm


def test_sensor_noise_keeps_missing_depth_missing(noisy: tuple[np.ndarray, np.ndarray]):
    assert (noisy[1][:40] == 0).all()


def test_sensor_noise_makes_holes_at_depth_edges(noisy: tuple[np.ndarray, np.ndarray]):
    assert (noisy[1][100:400, 318:322] == 0).mean() > 0.3


def test_sensor_noise_makes_few_holes_on_flat_surfaces(noisy: tuple[np.ndarray, np.ndarray]):
    assert (noisy[1][100:400, 50:250] == 0).mean() < 0.02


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


@pytest.fixture(scope="module")
def random_chroma(dataset: Path) -> dict[int, np.ndarray]:
    return _chromaticities(dataset)


def test_every_class_is_shown_twice(random_chroma: dict[int, np.ndarray]):
    assert len({c for c, v in random_chroma.items() if len(v) >= 2}) == len(CLASSES)


def test_colours_differ_between_frames_by_default(random_chroma: dict[int, np.ndarray]):
    for c, v in random_chroma.items():
        if len(v) >= 2:
            assert np.ptp(v, axis=0).max() > 0.1, (c, v)


@pytest.fixture(scope="module")
def fixed_chroma(fixed_dataset: Path) -> dict[int, np.ndarray]:
    return _chromaticities(fixed_dataset)


def test_fixed_colours_are_the_same_in_every_frame(fixed_chroma: dict[int, np.ndarray]):
    for c, v in fixed_chroma.items():
        assert len(v) >= 2 and np.ptp(v, axis=0).max() < 0.01, (c, v)


def test_fixed_colours_are_the_class_colours(fixed_chroma: dict[int, np.ndarray]):
    for c, v in fixed_chroma.items():
        expected = class_color(c) * 255 + 1
        np.testing.assert_allclose(v[0], expected / expected.sum(), atol=0.01)


@pytest.fixture(scope="module")
def digests(dataset: Path, fixed_dataset: Path) -> tuple[dict[str, str], dict[str, str]]:
    """Same seed, random and fixed colours: the files' digests of both."""
    return _digest(dataset), _digest(fixed_dataset)


def test_appearance_writes_the_same_files(digests):
    random, fixed = digests
    assert random.keys() == fixed.keys()


def test_appearance_changes_every_colour_image(digests):
    random, fixed = digests
    colour = {k for k in random if k.endswith("-color.png")}
    assert len(colour) == 6
    assert all(random[k] != fixed[k] for k in colour)


def test_appearance_changes_nothing_else(digests):
    """The same scenes (depth, labels, poses, lists, models) in both modes."""
    random, fixed = digests
    same = [k for k in random if not k.endswith("-color.png") and k != "synth.json"]
    assert len(same) > 20 and all(random[k] == fixed[k] for k in same)


def test_synth_json_records_fixed_colours(fixed_dataset: Path):
    assert json.loads((fixed_dataset / "synth.json").read_text())["config"]["fixed_colours"]


@pytest.fixture(scope="module")
def bowl(meshes):
    return scene_object("024_bowl", registry.class_id("024_bowl"), meshes["024_bowl"])


@pytest.fixture(scope="module")
def bowl_colours(bowl) -> list[np.ndarray]:
    """The bowl's random vertex colours in frames 0-7 of seed 3."""
    return [object_colors(SynthConfig(seed=3), i, bowl) for i in range(8)]


def test_object_colors_are_rgb_per_vertex(bowl, bowl_colours: list[np.ndarray]):
    for c in bowl_colours:
        assert c.shape == (len(bowl.mesh.vertices), 3) and 0 <= c.min() and c.max() <= 1


def test_object_colors_are_a_texture(bowl_colours: list[np.ndarray]):
    for c in bowl_colours:
        assert c.std(0).max() > 0.02  # a texture, not one colour


def test_object_colors_differ_between_frames(bowl_colours: list[np.ndarray]):
    means = np.array([c.mean(0) for c in bowl_colours])
    assert np.abs(means[0] - means[1]).max() > 0.05
    assert means.std(0).min() > 0.1


def test_object_colors_are_determined_by_seed_and_frame(bowl, bowl_colours: list[np.ndarray]):
    np.testing.assert_array_equal(object_colors(SynthConfig(seed=3), 1, bowl), bowl_colours[1])


def test_object_colors_change_with_the_seed(bowl, bowl_colours: list[np.ndarray]):
    other = object_colors(SynthConfig(seed=4), 1, bowl)
    assert np.abs(other.mean(0) - bowl_colours[1].mean(0)).max() > 0.01


def test_fixed_object_colors_are_the_class_colours_in_every_frame(bowl):
    fixed = SynthConfig(seed=3, fixed_colours=True)
    class_colours = vertex_colors(bowl.class_id, len(bowl.mesh.vertices))
    np.testing.assert_array_equal(object_colors(fixed, 0, bowl), class_colours)
    np.testing.assert_array_equal(object_colors(fixed, 5, bowl), class_colours)


@pytest.fixture(scope="module")
def lights() -> list:
    """The lighting of frames 0-199 of seed 3."""
    cfg = SynthConfig(seed=3)
    return [random_lighting(appearance_rng(cfg, i, 0)) for i in range(200)]


def test_light_directions_are_unit_vectors(lights: list):
    directions = np.array([light.direction for light in lights])
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0)


def test_light_comes_from_within_70_degrees_of_the_camera(lights: list):
    cos = -np.array([light.direction for light in lights])[:, 2]  # towards the camera
    assert cos.min() >= np.cos(np.deg2rad(70)) - 1e-12
    assert cos.min() < np.cos(np.deg2rad(60)) and cos.max() > 0.99  # the old range: 0.66-1


def test_ambient_light_is_015_to_06(lights: list):
    ambient = np.array([light.ambient for light in lights])
    assert 0.15 <= ambient.min() < 0.2 and 0.55 < ambient.max() <= 0.6


def test_light_colour_is_bright_and_tinted(lights: list):
    colour = np.array([light.color for light in lights])
    assert (colour.max(1) >= 0.75 - 1e-12).all() and (colour <= 1).all()
    assert (colour.min(1) / colour.max(1)).min() < 0.85  # tinted


def test_lighting_is_determined_by_seed_and_frame(lights: list):
    again = random_lighting(appearance_rng(SynthConfig(seed=3), 7, 0))
    np.testing.assert_array_equal(again.direction, lights[7].direction)
    assert again.ambient == lights[7].ambient


def test_vertex_colors_are_the_class_colour_shaded():
    """One shade in [0.85, 1.15] per vertex times the class colour, clipped to 1."""
    base = class_color(13)
    colours = vertex_colors(13, 50)
    assert colours.shape == (50, 3)
    shade = colours[:, np.argmin(base)] / base.min()  # the darkest channel never clips
    assert 0.85 <= shade.min() and shade.max() <= 1.15
    np.testing.assert_allclose(colours, np.clip(base * shade[:, None], 0, 1), rtol=1e-12)


# ---------------------------------------------------------------------------- older datasets


@pytest.fixture(scope="module")
def before_fixed_colours(fixed_dataset: Path, meshes, tmp_path_factory) -> dict:
    """A copy of ``fixed_dataset`` whose synth.json lacks the option (written before it
    existed), resumed first without and then with fixed colours."""
    out = tmp_path_factory.mktemp("old") / "ds"
    shutil.copytree(fixed_dataset, out)
    record = json.loads((out / "synth.json").read_text())
    del record["config"]["fixed_colours"]
    (out / "synth.json").write_text(json.dumps(record))
    cfg = SynthConfig(frames=6, seed=3, test_fraction=0.34)
    with pytest.raises(YCBFormatError) as refused:
        synthesize(out, cfg, meshes)
    result = synthesize(out, SynthConfig(**{**vars(cfg), "fixed_colours": True}), meshes)
    return {"out": out, "refused": refused.value, "result": result}


def test_dataset_from_before_fixed_colours_refuses_random_colours(before_fixed_colours: dict):
    """A synth.json without the option is a dataset in class colours."""
    assert "other settings" in str(before_fixed_colours["refused"])


def test_dataset_from_before_fixed_colours_resumes_with_them(before_fixed_colours: dict):
    result = before_fixed_colours["result"]
    assert result.kept == 6 and result.written == 0


def test_resumed_old_dataset_keeps_its_bytes(before_fixed_colours: dict, fixed_dataset: Path):
    assert _digest(before_fixed_colours["out"]) == _digest(fixed_dataset)
