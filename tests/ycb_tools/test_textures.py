"""Textured rendering: UV-mapped textures in the renderer, YCB-Video textured models read and
checked (ycb_tools.textures), and their colours against real frames."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from ycb_tools import YCBFormatError, registry
from ycb_tools.mesh_files import MeshSource
from ycb_tools.textures import (
    MAX_TEXTURE_SIZE,
    check_points,
    load_textured,
    read_texture,
    textured_sources,
)

render = pytest.importorskip("ycb_tools.render")

W, H = 160, 120
K = np.array([[200.0, 0, 79.5], [0, 200.0, 59.5], [0, 0, 1]])
RED, GREEN, BLUE, WHITE = (220, 30, 30), (30, 200, 40), (40, 50, 210), (255, 255, 255)


def _quad_texture() -> np.ndarray:
    """A 64 x 64 texture: top half green, bottom-left red, bottom-right blue (row 0 on top)."""
    tex = np.zeros((64, 64, 3), np.uint8)
    tex[:32] = GREEN
    tex[32:, :32] = RED
    tex[32:, 32:] = BLUE
    return tex


def _quad():
    """A 0.4 m square (80 px at 1 m) facing the camera, UV (0, 0) at its bottom-left as seen."""
    # camera y points down: the image's top is y = -0.2
    vertices = np.array([[-0.2, 0.2, 0], [0.2, 0.2, 0], [0.2, -0.2, 0], [-0.2, -0.2, 0]])
    uvs = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.float64)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    return vertices, faces, uvs


@pytest.fixture(scope="module")
def renderer(renderer_available):
    r = render.Renderer(W, H)
    v, f, uv = _quad()
    r.add_mesh(1, v, f, np.ones((4, 3)), cull_back_faces=False, uvs=uv, texture=_quad_texture())
    yield r
    r.release()


POSE = np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1.0], [0, 0, 0, 1]])


def _image(renderer, **kw) -> np.ndarray:
    return renderer.render(K, [(1, POSE, 1)], ambient=1.0, **kw).rgb.astype(int)


def test_texture_is_drawn_the_right_way_up(renderer):
    rgb = _image(renderer)
    # the quad spans 40 px each side of the centre: top half green, bottom-left red, right blue
    assert np.abs(rgb[30, 80] - GREEN).max() <= 2
    assert np.abs(rgb[90, 60] - RED).max() <= 2
    assert np.abs(rgb[90, 100] - BLUE).max() <= 2


def test_vertex_colours_tint_the_texture(renderer):
    renderer.set_colors(1, np.full((4, 3), 0.5), use_texture=True)
    rgb = _image(renderer)
    renderer.set_colors(1, np.ones((4, 3)), use_texture=True)
    assert np.abs(rgb[30, 80] - np.array(GREEN) * 0.5).max() <= 2


def test_set_colors_switches_the_texture_off_and_on(renderer):
    renderer.set_colors(1, np.tile([[0.0, 0.0, 1.0]], (4, 1)))
    off = _image(renderer)
    renderer.set_colors(1, np.ones((4, 3)), use_texture=True)
    on = _image(renderer)
    assert (off[30, 80] == [0, 0, 255]).all() and (off[90, 60] == [0, 0, 255]).all()
    assert np.abs(on[30, 80] - GREEN).max() <= 2


def test_small_objects_are_filtered_not_aliased(renderer):
    """A 1-texel checkerboard 8 texels a pixel: mipmaps average it to grey, where one texel
    sampled per pixel would give black or white."""
    v, f, uv = _quad()
    checker = ((np.indices((64, 64)).sum(0) % 2) * 255).astype(np.uint8)
    renderer.add_mesh(7, v, f, np.ones((4, 3)), False, uvs=uv, texture=np.dstack([checker] * 3))
    far = POSE.copy()
    far[2, 3] = 10.0  # the quad is 8 px across
    rgb = renderer.render(K, [(7, far, 1)], ambient=1.0).rgb.astype(float)
    inside = rgb[57:62, 77:82].reshape(-1, 3)
    assert np.abs(inside - 127.5).max() < 40


def test_specular_highlight_brightens_where_the_light_reflects(renderer):
    plain = _image(renderer, light_dir=(0, 0, -1))
    renderer.set_colors(1, np.ones((4, 3)), use_texture=True)
    lit = renderer.render(
        K, [(1, POSE, 1)], ambient=0.3, light_dir=(0, 0, -1), specular=0.5, shininess=16
    ).rgb.astype(int)
    dull = renderer.render(K, [(1, POSE, 1)], ambient=0.3, light_dir=(0, 0, -1)).rgb.astype(int)
    assert (lit[60, 80] > dull[60, 80]).all()
    assert (plain == _image(renderer, light_dir=(0, 0, -1))).all()  # specular 0: unchanged


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"uvs": np.zeros((4, 2))}, "uvs and texture go together"),
        ({"uvs": np.full((4, 2), 1.5), "texture": _quad_texture()}, r"in \[0, 1\]"),
        ({"uvs": np.zeros((3, 2)), "texture": _quad_texture()}, r"uvs must be \(V, 2\)"),
        ({"uvs": np.zeros((4, 2)), "texture": np.zeros((8, 8, 3))}, "uint8 RGB"),
    ],
)
def test_bad_textures_are_refused(renderer, kw, message):
    v, f, _ = _quad()
    with pytest.raises(ValueError, match=message):
        renderer.add_mesh(5, v, f, np.ones((4, 3)), **kw)


def test_use_texture_needs_a_texture(renderer):
    v, f, _ = _quad()
    renderer.add_mesh(6, v, f, np.ones((4, 3)))
    assert not renderer.has_texture(6) and renderer.has_texture(1)
    with pytest.raises(ValueError, match="has no texture"):
        renderer.set_colors(6, np.ones((4, 3)), use_texture=True)


def test_bad_render_settings_are_refused(renderer):
    with pytest.raises(ValueError, match="specular"):
        renderer.render(K, [(1, POSE, 1)], specular=2.0)


# ------------------------------------------------------------ textured model folders


def _write_model(folder: Path, uv_shift: float = 0.0, texture: bytes | None = None) -> Path:
    """A textured tetrahedron model folder NAME/ (OBJ with vt, texture PNG, points.xyz)."""
    folder.mkdir(parents=True, exist_ok=True)
    v = np.array([[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0], [0, 0, 0.05]])
    uv = np.array([[0.1, 0.1], [0.9, 0.1], [0.1, 0.9], [0.5, 0.5]]) + uv_shift
    faces = [[1, 3, 2], [1, 2, 4], [1, 4, 3], [2, 3, 4]]
    lines = ["mtllib ./textured_simple.obj.mtl", "usemtl material_0"]
    lines += [f"v {x} {y} {z}" for x, y, z in v]
    lines += [f"vt {a} {b}" for a, b in uv]
    lines += [f"f {a}/{a} {b}/{b} {c}/{c}" for a, b, c in faces]
    (folder / "textured_simple.obj").write_text("\n".join(lines) + "\n")
    (folder / "textured_simple.obj.mtl").write_text(
        "newmtl material_0\nKd 1 1 1\nmap_Kd texture_map.png\n"
    )
    if texture is None:
        texture = cv2.imencode(".png", _quad_texture()[:, :, ::-1])[1].tobytes()  # BGR
    (folder / "texture_map.png").write_bytes(texture)
    pts = v + np.random.default_rng(0).normal(0, 1e-4, v.shape)
    (folder / "points.xyz").write_text("".join(f"{x} {y} {z}\n" for x, y, z in pts))
    return folder


def test_sources_of_a_models_folder(tmp_path: Path):
    _write_model(tmp_path / "models" / "obj_a")
    (tmp_path / "models" / "not_a_model").mkdir()
    sources = textured_sources(tmp_path / "models")
    assert [s.name for s in sources] == ["obj_a"]
    s = sources[0]
    assert s.kind == "textured" and s.texture.name == "texture_map.png"
    assert s.points == tmp_path / "models" / "obj_a" / "points.xyz"
    # wanted names without a folder are left out (drawn untextured)
    assert textured_sources(tmp_path / "models", ["obj_a", "other"]) == sources


def test_a_textured_model_loads_with_uvs_and_texture(tmp_path: Path):
    source = textured_sources(_write_model(tmp_path / "m" / "obj").parent)[0]
    model = load_textured(source)
    assert model.uvs.shape == (4, 2) and model.texture.shape == (64, 64, 3)
    assert (model.texture[0, 0] == GREEN).all()  # RGB, row 0 on top
    assert len(model.welded.vertices) == 4 and model.welded.is_watertight


@pytest.mark.parametrize(
    ("setup", "message"),
    [
        (lambda f: (f / "texture_map.png").unlink(), "texture is missing"),
        (lambda f: (f / "texture_map.png").write_bytes(b""), "texture is empty"),
        (lambda f: (f / "textured_simple.obj").unlink(), r"no textured mesh"),
    ],
)
def test_missing_files_are_named_before_loading(tmp_path: Path, setup, message):
    folder = _write_model(tmp_path / "models" / "obj")
    setup(folder)
    with pytest.raises(YCBFormatError, match=message) as e:
        textured_sources(tmp_path / "models", ["obj"])
    assert str(folder) in str(e.value)


def test_missing_models_folder(tmp_path: Path):
    with pytest.raises(YCBFormatError, match="textured models folder not found"):
        textured_sources(tmp_path / "nope")


def test_unreadable_texture_is_named(tmp_path: Path):
    folder = _write_model(tmp_path / "models" / "obj", texture=b"not a png at all")
    with pytest.raises(YCBFormatError, match="not a readable image") as e:
        load_textured(textured_sources(tmp_path / "models")[0])
    assert "texture_map.png" in str(e.value) and str(folder) in str(e.value)


def test_uvs_out_of_range_are_refused(tmp_path: Path):
    _write_model(tmp_path / "models" / "obj", uv_shift=0.5)
    with pytest.raises(YCBFormatError, match=r"out of range \[0, 1\]: 0\.600\.\.1\.400"):
        load_textured(textured_sources(tmp_path / "models")[0])


def test_a_mesh_off_its_points_says_by_how_much(tmp_path: Path):
    folder = _write_model(tmp_path / "models" / "obj")
    pts = np.loadtxt(folder / "points.xyz") + [0.02, 0, 0]
    np.savetxt(folder / "points.xyz", pts)
    with pytest.raises(
        YCBFormatError, match=r"offset by 20\.0 mm \(-20\.0, [+-]0\.0, [+-]0\.0\)"
    ) as e:
        load_textured(textured_sources(tmp_path / "models")[0])
    assert "textured_simple.obj" in str(e.value)


def test_check_points_passes_a_matching_mesh():
    v = np.random.default_rng(1).uniform(-0.05, 0.05, (500, 3))
    assert check_points(v, v[:100] + 1e-4, Path("m.obj"), Path("points.xyz")) < 2e-4


def test_large_textures_are_shrunk(tmp_path: Path):
    path = tmp_path / "big.png"
    cv2.imwrite(str(path), np.full((2048, 1024, 3), 128, np.uint8))
    tex = read_texture(path)
    assert tex.shape == (MAX_TEXTURE_SIZE, MAX_TEXTURE_SIZE // 2, 3)


def test_source_kind_and_texture_go_together(tmp_path: Path):
    with pytest.raises(ValueError, match="texture goes with kind"):
        MeshSource("x", tmp_path / "x.obj", "textured")
    with pytest.raises(ValueError, match="texture goes with kind"):
        MeshSource("x", tmp_path / "x.obj", "file", texture=tmp_path / "t.png")


# ------------------------------------------------------------ the real YCB-Video models


@pytest.fixture(scope="session")
def textured_models(shared_data: Path) -> Path:
    folder = shared_data / "ycbv_textures" / "models"
    if not folder.is_dir():
        pytest.skip(f"textured YCB-Video models not found at {folder}")
    return folder


@pytest.fixture(scope="session")
def real_dev(shared_data: Path) -> Path:
    folder = shared_data / "ycbv_real_dev"
    if not (folder / "data").is_dir():
        pytest.skip(f"real dev frames not found at {folder}")
    return folder


def test_every_ycbv_model_has_a_texture(textured_models: Path, ycb_sample_root: Path):
    sources = textured_sources(textured_models, points=ycb_sample_root / "models")
    assert [s.name for s in sources] == list(registry.CLASS_NAMES)
    assert all(s.points is not None for s in sources)


def test_real_frame_colours_match_the_textures(
    textured_models: Path, ycb_sample_root: Path, real_dev: Path, renderer_available
):
    """The objects of a real frame drawn at their GT poses: inside the GT masks the textured
    rendering's colours are close to the real image's, much closer than random colours."""
    from ycb_tools.reader import YCBVideo
    from ycb_tools.realism import add_objects, colour_difference
    from ycb_tools.scene_cache import scene_objects
    from ycb_tools.synth import random_vertex_colors

    frame = YCBVideo(ycb_sample_root).frame("data/0000/000001")
    names = [registry.class_name(c) for c in frame.poses]
    sources = textured_sources(textured_models, names, ycb_sample_root / "models")
    objects, _, _ = scene_objects([(s.name, registry.class_id(s.name), s) for s in sources], None)
    rng = np.random.default_rng(0)
    with render.Renderer(640, 480) as r:
        add_objects(r, objects)
        items = [(c, np.vstack([P, [0, 0, 0, 1]]), c) for c, P in frame.poses.items()]
        textured = r.render(frame.K, items, ambient=0.5)
        for o in objects:
            r.set_colors(o.class_id, random_vertex_colors(o.mesh.vertices, rng))
        random = r.render(frame.K, items, ambient=0.5)
    for c in frame.poses:
        mask = (frame.label == c) & (textured.label == c)
        assert mask.sum() > 0.95 * (frame.label == c).sum()  # the GT labels are these shapes
        real = colour_difference(frame.rgb, textured.rgb, mask)["mean"]
        fake = colour_difference(frame.rgb, random.rgb, mask)["mean"]
        assert real < 30 and real < 0.6 * fake, (c, real, fake)


# ------------------------------------------------------------ the commands


def test_format_errors_cross_process_boundaries():
    import pickle

    e = pickle.loads(pickle.dumps(YCBFormatError("a/b.png", "texture is not a readable image")))
    assert isinstance(e, YCBFormatError) and str(e) == "a/b.png: texture is not a readable image"
    assert e.path == "a/b.png" and e.problem == "texture is not a readable image"


def test_synth_names_a_bad_texture_with_workers(tmp_path: Path, renderer_available, capsys):
    """The error of a rendering process reaches the command whole: exit 2, the file named."""
    from ycb_tools.cli import main

    models = tmp_path / "models"
    folder = _write_model(models / "obj", texture=b"not a png")
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    (meshes / "obj.obj").write_bytes((folder / "textured_simple.obj").read_bytes())
    (meshes / "other.obj").write_bytes((folder / "textured_simple.obj").read_bytes())
    argv = ["synth", "--out", str(tmp_path / "out"), "--frames", "2", "--workers", "2",
            "--meshes", str(meshes), "--textures", str(models)]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "texture_map.png: texture is not a readable image" in err
    assert not (tmp_path / "out" / "synth.json").exists()


def test_synth_points_without_textures_is_refused(tmp_path: Path, capsys):
    from ycb_tools.cli import main

    assert main(["synth", "--out", str(tmp_path / "o"), "--points", str(tmp_path)]) == 2
    assert "--points goes with --textures" in capsys.readouterr().err


def test_realism_command_on_real_frames(
    textured_models: Path, ycb_sample_root: Path, tmp_path: Path, renderer_available, capsys
):
    import json

    from ycb_tools.cli import main

    listing = tmp_path / "real.txt"
    listing.write_text("0000/000001\n0000/000002\n")
    out = tmp_path / "realism"
    argv = ["realism", "--root", str(ycb_sample_root), "--list", str(listing),
            "--textures", str(textured_models), "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    summary = json.loads((out / "realism.json").read_text())
    assert summary["frames"] == 2 and (out / "overlay.png").exists()
    objects = summary["colour"]["objects"]
    assert set(objects) == {"009_gelatin_box", "025_mug", "061_foam_brick"}
    assert all(o["texture_mean"] < o["random_mean"] for o in objects.values())
    depth = summary["depth"]
    assert set(depth) == {"sensor", "exact", "simple", "xtion"}
    assert depth["exact"]["holes_interior"] == 0.0 and depth["sensor"]["holes_interior"] > 0
    assert "colour difference" in capsys.readouterr().out


# ------------------------------------------------------------ shadows


@pytest.fixture(scope="module")
def shadow_scene(renderer_available):
    """A grey floor 1.2 m away facing the camera, a red 10 cm box 10 cm in front of it, lit
    from the upper right (towards the light: +x, -y, and the camera's side)."""
    from ycb_tools.clutter import distractor_meshes

    K640 = registry.DEFAULT_CAMERA.K
    r = render.Renderer(640, 480)
    floor = np.array([[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0.0]])
    r.add_mesh(1, floor, np.array([[0, 1, 2], [0, 2, 3]]), np.full((4, 3), 0.8), False)
    bv, bf = distractor_meshes()["box"]
    r.add_mesh(2, bv, bf, np.tile([[0.9, 0.2, 0.2]], (len(bv), 1)))
    P1, P2 = np.eye(4), np.eye(4)
    P1[2, 3] = 1.2
    P2[:3, :3] = np.diag([0.1, 0.1, 0.1])
    P2[:3, 3] = [0, 0, 1.0]
    items = [(1, P1, 1), (2, P2, 2)]
    light = (0.4, -0.3, -1.0)
    plain = r.render(K640, items, light_dir=light, ambient=0.3)
    shadowed = r.render(K640, items, light_dir=light, ambient=0.3, shadows=True)
    again = r.render(K640, items, light_dir=light, ambient=0.3)
    yield plain, shadowed, again
    r.release()


def test_shadows_change_only_the_shadowed_colours(shadow_scene):
    plain, shadowed, again = shadow_scene
    assert (plain.rgb == again.rgb).all()  # shadows off after a shadowed render: as before
    assert (plain.depth == shadowed.depth).all() and (plain.label == shadowed.label).all()
    changed = (plain.rgb != shadowed.rgb).any(-1)
    assert (plain.label[changed] == 1).all()  # only the floor darkens (nothing shades the box)


def test_the_box_casts_its_shadow_away_from_the_light(shadow_scene):
    plain, shadowed, _ = shadow_scene
    dark = (shadowed.label == 1) & (shadowed.rgb.sum(-1) < plain.rgb.sum(-1) - 30)
    rows, cols = np.nonzero(dark)
    assert 3000 < len(rows) < 20000
    box_rows, box_cols = np.nonzero(plain.label == 2)
    assert cols.mean() < box_cols.mean() and rows.mean() > box_rows.mean()  # lower left
    # in the shadow the floor has the ambient light alone: 0.8 * 0.3 of white
    assert np.abs(np.median(shadowed.rgb[dark], axis=0) - 0.8 * 0.3 * 255).max() <= 2
