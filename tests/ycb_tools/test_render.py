"""ycb_tools.render: the off-screen renderer against independent references."""

from __future__ import annotations

import sys
from dataclasses import dataclass

import cv2
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from ycb_tools import registry
from ycb_tools.meshes import load_model_mesh
from ycb_tools.render import (
    Renderer,
    RendererUnavailable,
    RenderOutput,
    is_closed_outward,
    projection_from_K,
)
from ycb_tools.reprojection import ray_depth, silhouette

# References: trimesh ray casting for depth and first hits, projected triangles (cv2) for the
# label silhouette, analytic Lambert shading of a sphere, and single-pixel triangles for the
# pixel convention.
W, H = 640, 480
K = registry.DEFAULT_CAMERA.K
BACK, FRONT = 1, 2  # mesh keys, also the labels
LIGHT = (0.3, -0.4, -1.0)
SAMPLES = 300  # pixels per label compared with the ray cast


def _pose(rotvec, t) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    pose[:3, 3] = t
    return pose


# the mustard bottle stands 0.6 m away in front of the cracker box at 0.85 m, hiding part of it
SCENE = {
    BACK: ("003_cracker_box", _pose([0.3, 0.5, 0.2], [0.02, 0.0, 0.85])),
    FRONT: ("006_mustard_bottle", _pose([-1.2, 0.4, 0.3], [-0.03, 0.02, 0.6])),
}


@dataclass(frozen=True)
class Scene:
    items: list
    out: RenderOutput
    posed: dict  # key -> trimesh.Trimesh in the camera frame


@pytest.fixture(scope="module")
def renderer():
    try:
        r = Renderer(W, H)
    except RendererUnavailable as e:
        pytest.skip(f"no offscreen OpenGL on this machine: {e}")
    yield r
    r.release()


@pytest.fixture(scope="module")
def scene(renderer) -> Scene:
    rng = np.random.default_rng(0)
    items, posed = [], {}
    for key, (name, pose) in SCENE.items():
        mesh = load_model_mesh(name)
        base = rng.uniform(0.3, 0.9, 3)
        colors = np.clip(base + 0.05 * rng.standard_normal((len(mesh.vertices), 3)), 0, 1)
        renderer.add_mesh(key, mesh.vertices, mesh.faces, colors)
        items.append((key, pose, key))
        vertices_cam = mesh.vertices @ pose[:3, :3].T + pose[:3, 3]
        posed[key] = trimesh.Trimesh(vertices_cam, mesh.faces, process=False)
    return Scene(items, renderer.render(K, items, light_dir=LIGHT), posed)


def _sample(mask: np.ndarray, n: int, seed: int):
    rows, cols = np.nonzero(mask)
    keep = np.random.default_rng(seed).choice(len(rows), min(n, len(rows)), replace=False)
    return rows[keep], cols[keep]


def test_output_types(scene: Scene):
    out = scene.out
    assert out.rgb.shape == (H, W, 3) and out.rgb.dtype == np.uint8
    assert out.depth.shape == (H, W) and out.depth.dtype == np.float32
    assert out.label.shape == (H, W) and out.label.dtype == np.uint8
    assert set(np.unique(out.label)) == {0, BACK, FRONT}


@pytest.mark.parametrize("label", [BACK, FRONT])
def test_depth_matches_ray_cast(scene: Scene, label: int):
    """Interior pixels (2 px from any other label): rendered z = ray-cast z, sub-millimetre."""
    mask = scene.out.label == label
    interior = cv2.erode(mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    rows, cols = _sample(interior, SAMPLES, seed=label)
    assert len(rows) == SAMPLES
    both = trimesh.util.concatenate(list(scene.posed.values()))
    z = ray_depth(both, rows, cols, K)
    assert np.isfinite(z).all()
    err = np.abs(scene.out.depth[rows, cols].astype(np.float64) - z)
    assert err.max() < 0.5e-3
    assert np.median(err) < 0.01e-3


@pytest.mark.parametrize("label", [BACK, FRONT])
def test_label_is_first_hit(scene: Scene, label: int):
    """Pixels labelled k (edges included) are hit first by mesh k."""
    rows, cols = _sample(scene.out.label == label, SAMPLES, seed=10 + label)
    keys = list(scene.posed)
    z = np.stack([ray_depth(scene.posed[k], rows, cols, K) for k in keys])
    z = np.where(np.isnan(z), np.inf, z)
    first = np.array(keys)[np.argmin(z, axis=0)]
    hit = np.isfinite(z).any(axis=0)
    assert np.mean(hit & (first == label)) >= 0.99


def test_front_label_matches_silhouette(scene: Scene):
    posed = scene.posed[FRONT]
    projected = silhouette(posed.vertices, posed.faces, K, (H, W))
    rendered = scene.out.label == FRONT
    iou = (projected & rendered).sum() / (projected | rendered).sum()
    assert iou > 0.98


@pytest.fixture(scope="module")
def on_blue(renderer, scene: Scene) -> RenderOutput:
    """The scene rendered again on a (0.2, 0.4, 0.6) background."""
    return renderer.render(K, scene.items, light_dir=LIGHT, background=(0.2, 0.4, 0.6))


def test_background_has_no_depth(on_blue: RenderOutput):
    empty = on_blue.label == 0
    assert empty.any()
    np.testing.assert_array_equal(on_blue.depth == 0, empty)
    assert (on_blue.depth[~empty] > 0.5).all()


def test_background_has_the_background_colour(on_blue: RenderOutput):
    empty = on_blue.label == 0
    np.testing.assert_array_equal(on_blue.rgb[empty], np.tile([51, 102, 153], (empty.sum(), 1)))


def test_background_colour_changes_nothing_else(on_blue: RenderOutput, scene: Scene):
    np.testing.assert_array_equal(on_blue.label, scene.out.label)
    empty = on_blue.label == 0
    np.testing.assert_array_equal(on_blue.rgb[~empty], scene.out.rgb[~empty])


def test_visible_alone_counts_hidden_pixels_too(renderer, scene: Scene):
    alone = renderer.visible_alone(K, scene.items)
    assert alone.dtype == np.int64 and alone.shape == (2,)
    visible = {k: int((scene.out.label == k).sum()) for k in (BACK, FRONT)}
    assert alone[0] > visible[BACK] + 1000  # the mustard bottle hides part of the box
    assert abs(alone[1] - visible[FRONT]) <= 3


def test_visible_alone_ignores_labels(renderer, scene: Scene):
    """Labels play no part, an item labelled 0 counts as well."""
    alone = renderer.visible_alone(K, scene.items)
    zero = renderer.visible_alone(K, [(FRONT, SCENE[FRONT][1], 0)])
    assert zero[0] == alone[1]


def test_visible_alone_off_screen_and_cut_by_near_plane(renderer):
    behind = _pose([0, 0, 0], [0, 0, -1.0])
    aside = _pose([0, 0, 0], [5.0, 0, 1.0])
    straddling = _pose([0, 0, 0], [0, 0, 0.1])  # the box's corners reach behind z = near
    counts = renderer.visible_alone(K, [(BACK, behind, 1), (BACK, aside, 1), (BACK, straddling, 1)])
    assert counts[0] == 0 and counts[1] == 0
    out = renderer.render(K, [(BACK, straddling, 1)])
    assert counts[2] == (out.label > 0).sum() > 0


def test_closed_outward_meshes_are_culled():
    """The closed cracker box is drawn with back faces culled; the mustard bottle mesh is
    open, hence never culled."""
    mesh = load_model_mesh(SCENE[BACK][0])
    assert is_closed_outward(mesh.vertices, mesh.faces)
    front = load_model_mesh(SCENE[FRONT][0])
    assert not is_closed_outward(front.vertices, front.faces)


@pytest.fixture(scope="module")
def unculled(renderer) -> int:
    """The key of the cracker box added again with back faces drawn (culling off)."""
    mesh = load_model_mesh(SCENE[BACK][0])
    key = 99
    renderer.add_mesh(key, mesh.vertices, mesh.faces, np.full((len(mesh.vertices), 3), 0.5), False)
    return key


def test_culling_leaves_images_unchanged(renderer, scene: Scene, unculled: int):
    """Drawing the back faces of the closed box too changes nothing."""
    items = [(unculled, SCENE[BACK][1], BACK), scene.items[1]]
    out = renderer.render(K, items, light_dir=LIGHT)
    np.testing.assert_array_equal(out.label, scene.out.label)
    np.testing.assert_allclose(out.depth, scene.out.depth, atol=1e-6, rtol=0)
    np.testing.assert_array_equal(
        renderer.visible_alone(K, items), renderer.visible_alone(K, scene.items)
    )


def test_culling_follows_a_mirroring_pose(renderer, unculled: int):
    """A mirroring pose turns the winding around."""
    mirrored = np.diag([-1.0, 1, 1, 1]) @ SCENE[BACK][1]
    culled, drawn = (renderer.render(K, [(k, mirrored, 1)]) for k in (BACK, unculled))
    assert (drawn.label == 1).sum() > 10_000
    np.testing.assert_array_equal(culled.label, drawn.label)
    np.testing.assert_allclose(culled.depth, drawn.depth, atol=1e-6, rtol=0)


def _sphere(renderer, key: int, color, center, radius):
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    renderer.add_mesh(key, sphere.vertices, sphere.faces, np.tile(color, (len(sphere.vertices), 1)))
    return _pose([0.4, 0.1, 0.0], center)


SPHERE_COLOR = np.array([0.8, 0.6, 0.4])
SPHERE_CENTER = np.array([0.05, -0.03, 0.7])
SPHERE_LIGHT = np.array([0.2, -0.3, -1.0]) / np.linalg.norm([0.2, -0.3, -1.0])


@pytest.fixture(scope="module")
def lit_sphere(renderer) -> dict:
    """A 10 cm sphere lit with ambient 0.2: its interior pixels, their rendered rgb and the
    analytic outward normal of each pixel's first hit; and its pose."""
    pose = _sphere(renderer, 10, SPHERE_COLOR, SPHERE_CENTER, 0.1)
    out = renderer.render(K, [(10, pose, 7)], light_dir=SPHERE_LIGHT, ambient=0.2)
    rows, cols = np.nonzero(cv2.erode((out.label == 7).astype(np.uint8), np.ones((3, 3))))
    # analytic: first hit of each pixel's ray with the sphere, its outward normal
    d = np.stack([(cols - K[0, 2]) / K[0, 0], (rows - K[1, 2]) / K[1, 1], np.ones(len(rows))], 1)
    center = SPHERE_CENTER
    a, b, c = (d * d).sum(1), -2 * d @ center, center @ center - 0.1**2
    s = (-b - np.sqrt(b * b - 4 * a * c)) / (2 * a)
    normal = (d * s[:, None] - center) / 0.1
    return {"pose": pose, "rgb": out.rgb[rows, cols], "normal": normal}


def test_lambert_shading_of_a_sphere(lit_sphere: dict):
    ambient = 0.2
    shade = ambient + (1 - ambient) * np.clip(lit_sphere["normal"] @ SPHERE_LIGHT, 0, None)
    expected = SPHERE_COLOR * shade[:, None]
    err = np.abs(lit_sphere["rgb"] / 255.0 - expected)
    assert np.percentile(err, 99) < 3 / 255 and err.max() < 6 / 255


def test_facing_the_light_is_brighter_than_grazing(lit_sphere: dict):
    """The light is on the camera side."""
    facing = lit_sphere["normal"] @ SPHERE_LIGHT
    brightness = lit_sphere["rgb"].sum(1)
    assert brightness[facing > 0.95].min() > brightness[facing < 0.3].max()


def test_full_ambient_is_the_vertex_colour(renderer, lit_sphere: dict):
    flat = renderer.render(K, [(10, lit_sphere["pose"], 7)], light_dir=SPHERE_LIGHT, ambient=1.0)
    lit = flat.label == 7
    assert np.abs(flat.rgb[lit].astype(int) - np.round(SPHERE_COLOR * 255)).max() <= 1


def test_albedo_is_the_unlit_colour_in_the_same_pass(renderer, lit_sphere: dict, scene: Scene):
    """``albedo=True`` adds the surfaces' unlit colours, drawn with the shading, highlight and
    shadows of the frame: the vertex colours where the sphere is, the background elsewhere;
    the other outputs stay as they are."""
    item = [(10, lit_sphere["pose"], 7)]
    kw = dict(light_dir=SPHERE_LIGHT, ambient=0.2, specular=0.8, shadows=True)
    plain = renderer.render(K, item, **kw)
    out = renderer.render(K, item, background=(0.2, 0.4, 0.6), albedo=True, **kw)
    assert plain.albedo is None and out.albedo is not None and out.albedo.dtype == np.uint8
    lit = out.label == 7
    assert np.abs(out.albedo[lit].astype(int) - np.round(SPHERE_COLOR * 255)).max() <= 1
    np.testing.assert_array_equal(out.albedo[~lit], np.tile([51, 102, 153], ((~lit).sum(), 1)))
    np.testing.assert_array_equal(out.rgb[lit], plain.rgb[lit])
    np.testing.assert_array_equal(out.depth, plain.depth)
    again = renderer.render(K, scene.items, light_dir=LIGHT, albedo=True)
    np.testing.assert_array_equal(again.rgb, scene.out.rgb)


def test_two_sided_shading(renderer):
    """A square whose normals face away from the camera is lit like one facing it."""
    square = np.array([[-0.05, -0.05, 0], [0.05, -0.05, 0], [0.05, 0.05, 0], [-0.05, 0.05, 0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    color = np.full((4, 3), 0.6)
    renderer.add_mesh(11, square, faces, color)
    renderer.add_mesh(12, square, faces[:, ::-1], color)
    pose = _pose([0.5, 0, 0], [0, 0, 0.5])  # tilted 29 degrees about x
    outs = [renderer.render(K, [(key, pose, 1)], ambient=0.1) for key in (11, 12)]
    np.testing.assert_array_equal(outs[0].label, outs[1].label)
    np.testing.assert_array_equal(outs[0].rgb, outs[1].rgb)
    lit = outs[0].label == 1
    expected = 255 * 0.6 * (0.1 + 0.9 * np.cos(0.5))
    assert np.abs(outs[0].rgb[lit].astype(float) - expected).max() <= 1


# (u0, v0): the pixel the triangle is centred on under K0; (du, dv): shift of the principal point
PIXEL_CASES = [(0, 0, 0, 0), (639, 479, 0, 0), (100, 37, 7, -3), (5, 470, 400.0, -400.0)]


@pytest.mark.parametrize(("u0", "v0", "du", "dv"), PIXEL_CASES)
def test_principal_point_moves_the_image(renderer, u0, v0, du, dv):
    """A triangle 0.3 px around pixel (u0, v0) of K0 covers exactly pixel (u0 + du, v0 + dv)
    when drawn with the principal point moved by (du, dv)."""
    K0 = np.array([[600.0, 0, 320.25], [0, 610.0, 240.75], [0, 0, 1]])
    angles = np.deg2rad([90, 210, 330])
    uv = np.stack([u0 + 0.3 * np.cos(angles), v0 + 0.3 * np.sin(angles)], 1)
    depth = 1.25
    vertices = np.linalg.solve(K0, np.c_[uv, np.ones(3)].T).T * depth
    renderer.add_mesh(20, vertices, np.array([[0, 1, 2]]), np.full((3, 3), 1.0))
    K1 = K0.copy()
    K1[0, 2] += du
    K1[1, 2] += dv
    out = renderer.render(K1, [(20, np.eye(4), 5)])
    rows, cols = np.nonzero(out.label)
    assert list(zip(rows, cols, strict=True)) == [(v0 + dv, u0 + du)]
    assert out.depth[int(v0 + dv), int(u0 + du)] == pytest.approx(depth, abs=1e-6)


def test_half_pixel_offset_covers_no_pixel(renderer):
    """Centred half-way between pixel centres, the same triangle covers none."""
    K0 = np.array([[600.0, 0, 320.0], [0, 600.0, 240.0], [0, 0, 1]])
    angles = np.deg2rad([90, 210, 330])
    for du, dv in [(0.5, 0.0), (0.0, 0.5), (-0.5, 0.0), (0.0, -0.5)]:
        uv = np.stack([200 + du + 0.3 * np.cos(angles), 100 + dv + 0.3 * np.sin(angles)], 1)
        vertices = np.linalg.solve(K0, np.c_[uv, np.ones(3)].T).T
        renderer.add_mesh(21, vertices, np.array([[0, 1, 2]]), np.full((3, 3), 1.0))
        assert not renderer.render(K0, [(21, np.eye(4), 5)]).label.any()


def test_projection_maps_pixel_centres_to_gl_window():
    """Pure math: camera point of pixel (u, v) -> GL window (u + 0.5, H - v - 0.5), depth in
    [-1, 1] between near and far."""
    K0 = np.array([[500.0, 2.0, 300.5], [0, 520.0, 200.25], [0, 0, 1]])
    P = projection_from_K(K0, W, H, near=0.1, far=10.0)
    rng = np.random.default_rng(0)
    uv = rng.uniform([0, 0], [W - 1, H - 1], (50, 2))
    z = rng.uniform(0.1, 10.0, 50)
    points = np.linalg.solve(K0, np.c_[uv, np.ones(50)].T).T * z[:, None]
    clip = np.c_[points, np.ones(50)] @ P.T
    np.testing.assert_allclose(clip[:, 3], z)
    ndc = clip[:, :3] / clip[:, 3:]
    window = np.stack([(ndc[:, 0] + 1) * W / 2, (ndc[:, 1] + 1) * H / 2], 1)
    np.testing.assert_allclose(window, np.stack([uv[:, 0] + 0.5, H - uv[:, 1] - 0.5], 1))
    near_far = np.array([[0, 0, 0.1, 1], [0, 0, 10.0, 1]]) @ P.T
    np.testing.assert_allclose(near_far[:, 2] / near_far[:, 3], [-1, 1], atol=1e-12)


def test_is_closed_outward():
    sphere = trimesh.creation.icosphere(subdivisions=1)
    assert is_closed_outward(sphere.vertices, sphere.faces)
    assert not is_closed_outward(sphere.vertices, sphere.faces[:, ::-1])  # inward
    assert not is_closed_outward(sphere.vertices, sphere.faces[1:])  # a hole


def test_mesh_can_be_replaced(renderer, scene: Scene):
    pose = SCENE[FRONT][1]
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.01)
    renderer.add_mesh(30, sphere.vertices, sphere.faces, np.full((len(sphere.vertices), 3), 0.5))
    small = renderer.visible_alone(K, [(30, pose, 1)])[0]
    mesh = load_model_mesh(SCENE[FRONT][0])
    renderer.add_mesh(30, mesh.vertices, mesh.faces, np.full((len(mesh.vertices), 3), 0.5))
    assert renderer.visible_alone(K, [(30, pose, 1)])[0] == (scene.out.label == FRONT).sum()
    assert small < 2000


@pytest.fixture(scope="module")
def recoloured(renderer) -> dict:
    """The mustard bottle added in gray (key 31), rendered, recoloured with set_colors to
    random colours and rendered again; the same colours through add_mesh (key 32)."""
    mesh = load_model_mesh(SCENE[FRONT][0])
    n = len(mesh.vertices)
    pose = SCENE[FRONT][1]
    renderer.add_mesh(31, mesh.vertices, mesh.faces, np.full((n, 3), 0.5))
    before = renderer.render(K, [(31, pose, 5)], light_dir=LIGHT)
    new = np.random.default_rng(1).uniform(0, 1, (n, 3))
    renderer.set_colors(31, new)
    after = renderer.render(K, [(31, pose, 5)], light_dir=LIGHT)
    renderer.add_mesh(32, mesh.vertices, mesh.faces, new)
    reference = renderer.render(K, [(32, pose, 5)], light_dir=LIGHT)
    return {"before": before, "after": after, "reference": reference, "new": new, "n": n}


def test_set_colors_gives_the_image_of_add_mesh(recoloured: dict):
    np.testing.assert_array_equal(recoloured["after"].rgb, recoloured["reference"].rgb)


def test_set_colors_leaves_the_geometry(recoloured: dict):
    before, after = recoloured["before"], recoloured["after"]
    np.testing.assert_array_equal(after.depth, before.depth)
    np.testing.assert_array_equal(after.label, before.label)


def test_set_colors_changes_the_colours(recoloured: dict):
    before, after = recoloured["before"], recoloured["after"]
    assert (before.label == 5).sum() > 10_000
    assert (after.rgb != before.rgb).any(axis=-1).mean() > 0.5 * (before.label == 5).mean()


def test_set_colors_full_ambient_is_the_new_colour(renderer, recoloured: dict):
    pose = SCENE[FRONT][1]
    renderer.set_colors(31, np.tile([0.2, 0.7, 0.9], (recoloured["n"], 1)))
    flat = renderer.render(K, [(31, pose, 5)], ambient=1.0)
    assert np.abs(flat.rgb[flat.label == 5].astype(int) - [51, 178, 230]).max() <= 1


def test_set_colors_leaves_visible_alone(renderer, recoloured: dict):
    pose = SCENE[FRONT][1]
    assert renderer.visible_alone(K, [(31, pose, 5)])[0] == (recoloured["before"].label == 5).sum()


@pytest.mark.parametrize(
    ("key", "colours", "message"),
    [
        (12345, lambda new: new, "unknown mesh key"),
        (31, lambda new: new[:-1], r"colors must be \(V, 3\)"),
        (31, lambda new: new + 1.0, r"RGB in \[0, 1\]"),
    ],
    ids=["unknown key", "too few colours", "outside 0-1"],
)
def test_set_colors_refuses_bad_input(renderer, recoloured: dict, key, colours, message):
    with pytest.raises(ValueError, match=message):
        renderer.set_colors(key, colours(recoloured["new"]))


@pytest.fixture(scope="module")
def tinted(renderer) -> dict:
    """A sphere at full ambient under white and under (1, 0.5, 0.25) light; its pose."""
    pose = _sphere(renderer, 13, SPHERE_COLOR, [0, 0, 0.7], 0.1)
    white = renderer.render(K, [(13, pose, 7)], ambient=1.0)
    tint = np.array([1.0, 0.5, 0.25])
    tinted = renderer.render(K, [(13, pose, 7)], ambient=1.0, light_color=tint)
    return {"pose": pose, "white": white, "tinted": tinted, "tint": tint}


def test_white_light_gives_the_vertex_colour(tinted: dict):
    lit = tinted["tinted"].label == 7
    assert lit.sum() > 10_000
    assert np.abs(tinted["white"].rgb[lit].astype(int) - np.round(SPHERE_COLOR * 255)).max() <= 1


def test_light_color_scales_all_light(tinted: dict):
    lit = tinted["tinted"].label == 7
    expected = np.round(SPHERE_COLOR * tinted["tint"] * 255)
    assert np.abs(tinted["tinted"].rgb[lit].astype(int) - expected).max() <= 1


def test_light_color_leaves_the_background_black(tinted: dict):
    lit = tinted["tinted"].label == 7
    assert (tinted["tinted"].rgb[~lit] == 0).all()  # the background is not lit


def test_light_color_above_1_is_refused(renderer, tinted: dict):
    with pytest.raises(ValueError, match="light_color"):
        renderer.render(K, [(13, tinted["pose"], 7)], light_color=(1.0, 1.5, 1.0))


def test_two_renderers_side_by_side(renderer, scene: Scene):
    """Each call makes its own context current, so a second renderer does not disturb the
    first."""
    with Renderer(64, 48) as other:
        sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.1)
        other.add_mesh(0, sphere.vertices, sphere.faces, np.full((len(sphere.vertices), 3), 1.0))
        small = other.render(K / [[10], [10], [1]], [(0, _pose([0, 0, 0], [0, 0, 1.0]), 3)])
        again = renderer.render(K, scene.items, light_dir=LIGHT)
        assert small.label.shape == (48, 64) and (small.label == 3).sum() > 100
    np.testing.assert_array_equal(again.label, scene.out.label)
    np.testing.assert_array_equal(again.depth, scene.out.depth)
    np.testing.assert_array_equal(again.rgb, scene.out.rgb)
    with pytest.raises(RuntimeError, match="released"):
        other.render(K, [])


_TRIANGLE = np.eye(3)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda r, items: r.render(K[:2], items), "K"),
        (lambda r, items: r.visible_alone(np.eye(4), items), "K"),
        (lambda r, items: r.render(K, [(12345, np.eye(4), 1)]), "key"),
        (lambda r, items: r.visible_alone(K, [(12345, np.eye(4), 1)]), "key"),
        (lambda r, items: r.render(K, [(BACK, np.eye(3), 1)]), "pose"),
        (lambda r, items: r.render(K, [(BACK, np.eye(4), 256)]), "label"),
        (
            lambda r, items: r.add_mesh(40, _TRIANGLE, np.array([[0, 1, 3]]), np.ones((3, 3))),
            "faces",
        ),
        (
            lambda r, items: r.add_mesh(40, _TRIANGLE, np.array([[0, -1, 2]]), np.ones((3, 3))),
            "faces",
        ),
        (
            lambda r, items: r.add_mesh(
                40, _TRIANGLE[:, :2], np.array([[0, 1, 2]]), np.ones((3, 3))
            ),
            "vertices",
        ),
        (
            lambda r, items: r.add_mesh(40, _TRIANGLE, np.array([[0, 1, 2]]), np.full((3, 3), 2.0)),
            "colors",
        ),
        (lambda r, items: r.render(K, items, light_dir=(0, 0, 0)), "light_dir"),
    ],
    ids=[
        "render 2x3 K",
        "visible_alone 4x4 K",
        "render unknown key",
        "visible_alone unknown key",
        "3x3 pose",
        "label 256",
        "face index too high",
        "negative face index",
        "2d vertices",
        "colours above 1",
        "zero light_dir",
    ],
)
def test_bad_input(renderer, scene: Scene, call, message: str):
    with pytest.raises(ValueError, match=message):
        call(renderer, scene.items)


def test_missing_egl_says_what_to_install(monkeypatch):
    moderngl = pytest.importorskip("moderngl")

    def no_egl(**kwargs):
        raise Exception("libEGL.so.1: cannot open shared object file")

    monkeypatch.setattr(moderngl, "create_standalone_context", no_egl)
    with pytest.raises(RendererUnavailable, match="apt-get install libegl1 libegl-mesa0"):
        Renderer(8, 8)


def test_missing_moderngl_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "moderngl", None)  # import now fails
    with pytest.raises(RendererUnavailable, match="pip install moderngl"):
        Renderer(8, 8)
