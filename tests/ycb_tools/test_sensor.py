"""ycb_tools.sensor (depth models, camera effects, imperfect labels) and ycb_tools.realism's
statistics, on images whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest

from ycb_tools import registry
from ycb_tools.realism import band_masks, colour_difference, depth_stats, merge_depth_stats
from ycb_tools.sensor import (
    XtionDepth,
    camera_effects,
    depth_edges,
    imperfect_labels,
    xtion_depth,
)

K = registry.DEFAULT_CAMERA.K
H, W = 480, 640


def _box_scene(z_table: float = 1.0, z_box: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    """A flat wall at ``z_table`` with a 160 x 120 px box face at ``z_box`` in the middle."""
    depth = np.full((H, W), z_table, np.float32)
    label = np.zeros((H, W), np.uint8)
    depth[180:300, 240:400] = z_box
    label[180:300, 240:400] = 1
    return depth, label


@pytest.fixture(scope="module")
def xtion() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    depth, label = _box_scene()
    return depth, label, xtion_depth(depth, K, np.random.default_rng(0))


def test_xtion_depth_is_in_millimetre_steps(xtion):
    _, _, out = xtion
    mm = out[out > 0] * 1000
    assert np.abs(mm - np.round(mm)).max() < 1e-3


def test_xtion_noise_grows_with_depth():
    rng = np.random.default_rng(1)
    m = XtionDepth(blob_fraction=0, dark_drop=0)
    spreads = []
    for z in (0.5, 1.5):
        flat = np.full((H, W), z, np.float32)
        out = xtion_depth(flat, K, rng, m)
        error = out[out > 0] - z
        spreads.append(error.std())
        expected = m.noise_a + m.noise_b * z**2
        assert expected * 0.7 < error.std() < expected * 1.3
    assert spreads[1] > 2 * spreads[0]


def test_xtion_holes_gather_at_depth_edges(xtion):
    depth, label, out = xtion
    interior, band, outer = band_masks(label == 1)
    assert (out[band] == 0).mean() > 3 * (out[interior] == 0).mean()
    assert 0.1 < (out[band] == 0).mean() < 0.6


def test_xtion_keeps_missing_depth_missing(xtion):
    depth, _, _ = xtion
    holed = depth.copy()
    holed[:50] = 0
    assert (xtion_depth(holed, K, np.random.default_rng(2))[:50] == 0).all()


def test_xtion_drops_dark_surfaces():
    flat = np.full((H, W), 0.8, np.float32)
    rgb = np.full((H, W, 3), 200, np.uint8)
    rgb[:, : W // 2] = 5  # a black left half
    m = XtionDepth(blob_fraction=0)
    out = xtion_depth(flat, K, np.random.default_rng(3), m, rgb=rgb)
    dark, bright = (out[:, : W // 2] == 0).mean(), (out[:, W // 2 :] == 0).mean()
    assert dark > 0.3 and bright < 0.01


def _black_and_printed_albedo() -> np.ndarray:
    """A black left half (a black plastic part) and a light right half printed with 1 px dark
    lines every 6 px (text on a label)."""
    albedo = np.full((H, W, 3), 200, np.uint8)
    albedo[:, : W // 2] = 8
    albedo[:, W // 2 :: 6] = 8
    return albedo


def test_xtion_drops_black_materials_not_print():
    flat = np.full((H, W), 0.8, np.float32)
    m = XtionDepth(blob_fraction=0, misregistration=0)
    out = xtion_depth(flat, K, np.random.default_rng(3), m, albedo=_black_and_printed_albedo())
    black, printed = (out[:, 8 : W // 2 - 8] == 0).mean(), (out[:, W // 2 + 8 :] == 0).mean()
    assert black > 0.8 and printed < 0.01


def test_xtion_albedo_replaces_the_shaded_colour_rule():
    """The sensor lights the scene with its own pattern: a bright material in a dark image (a
    shadow, a dim room) keeps its depth when the albedo is known."""
    flat = np.full((H, W), 0.8, np.float32)
    dark = np.full((H, W, 3), 3, np.uint8)
    bright = np.full((H, W, 3), 200, np.uint8)
    m = XtionDepth(blob_fraction=0, misregistration=0)
    shaded_only = xtion_depth(flat, K, np.random.default_rng(3), m, rgb=dark)
    with_albedo = xtion_depth(flat, K, np.random.default_rng(3), m, rgb=dark, albedo=bright)
    assert (shaded_only == 0).mean() > 0.3 and (with_albedo == 0).mean() < 0.01


def test_xtion_black_holes_move_with_the_misregistered_depth():
    """The holes lie where the black part is in the (shifted) depth image: along the shift,
    the black half's edge in the output is where the depth's own content moved to."""
    depth = np.full((H, W), 0.8, np.float32)
    depth[:, W // 2 :] = 0.0  # no surface on the right: only the black left half is seen
    albedo = np.full((H, W, 3), 200, np.uint8)
    albedo[:, : W // 2] = 8
    m = XtionDepth(blob_fraction=0, misregistration=4.0, edge_width=0, grazing_drop=0)
    out = xtion_depth(depth, K, np.random.default_rng(5), m, albedo=albedo)
    seen = (out > 0).sum(axis=0)
    assert seen[: W // 2 - 10].mean() < 0.2 * H  # the black part lost its depth ...
    assert (out[:, W // 2 + 10 :] == 0).all()  # ... and nothing appeared where none was


def test_xtion_refuses_an_albedo_of_another_size():
    flat = np.full((H, W), 0.8, np.float32)
    with pytest.raises(ValueError, match="albedo must be"):
        xtion_depth(flat, K, np.random.default_rng(0), albedo=np.zeros((H, W // 2, 3), np.uint8))


def test_xtion_is_fixed_by_the_generator(xtion):
    depth, _, out = xtion
    assert (xtion_depth(depth, K, np.random.default_rng(0)) == out).all()


def test_depth_edges_mark_both_sides_of_a_step():
    depth, label = _box_scene()
    edges = depth_edges(depth, 0.01)
    assert edges[179, 300] and edges[180, 300] and not edges[240, 320] and not edges[100, 100]


def test_camera_effects_change_the_image_within_bounds():
    rgb = np.random.default_rng(4).integers(40, 200, (H, W, 3)).astype(np.uint8)
    a = camera_effects(rgb, np.random.default_rng(5))
    b = camera_effects(rgb, np.random.default_rng(5))
    assert a.dtype == np.uint8 and a.shape == rgb.shape and (a == b).all()
    assert np.abs(a.astype(int) - rgb).mean() > 2
    brightness = a.mean() / rgb.mean()
    assert 0.6 < brightness < 1.6


def test_imperfect_labels_keep_the_objects_near_their_masks():
    label = np.zeros((H, W), np.uint8)
    label[100:200, 100:250] = 3
    label[250:400, 300:500] = 7
    out = imperfect_labels(label, np.random.default_rng(6))
    assert set(np.unique(out)) == {0, 3, 7}
    for c in (3, 7):
        a, b = label == c, out == c
        iou = (a & b).sum() / (a | b).sum()
        assert 0.8 < iou < 1.0


# ------------------------------------------------------------------ realism statistics


def test_band_masks_split_a_square():
    mask = np.zeros((40, 40), bool)
    mask[10:30, 10:30] = True
    interior, inner, outer = band_masks(mask, 3)
    assert interior.sum() == 14 * 14 and inner.sum() == 400 - 196
    assert not (interior & inner).any() and not (outer & mask).any()


def test_depth_stats_of_known_holes_and_noise():
    depth, label = _box_scene()
    reference = np.where(label == 1, depth, 0).astype(np.float32)
    rng = np.random.default_rng(7)
    noisy = depth + rng.normal(0, 0.002, depth.shape).astype(np.float32)
    interior, band, _ = band_masks(label == 1)
    noisy[band] = 0  # every edge pixel missing
    stats = depth_stats(noisy, reference, label, [1])
    s = merge_depth_stats([stats]).summary()
    assert s["holes_inner_band"] == 1.0 and s["holes_interior"] == 0.0
    assert s["holes_interior_by_object"] == {"1": 0.0}
    mid = s["noise"][1]  # 0.7-1.0 m
    assert mid["mad_mm"] == pytest.approx(2.0, rel=0.1)
    assert mid["fine_mm"] == pytest.approx(2.0 * np.sqrt(1 - 1 / 49), rel=0.1)


def test_depth_stats_count_each_object_interior():
    depth, label = _box_scene()
    label[180:300, 320:400] = 2  # the box's right half is another object
    reference = np.where(label > 0, depth, 0).astype(np.float32)
    holed = depth.copy()
    holed[180:300, 320:400] = 0  # the second object has no depth
    parts = [depth_stats(holed, reference, label, [1, 2]) for _ in range(2)]
    s = merge_depth_stats(parts).summary(["left_half", "right_half"])
    assert s["holes_interior_by_object"] == {"left_half": 0.0, "right_half": 1.0}
    assert s["holes_interior"] == pytest.approx(0.5, abs=0.02)


def test_colour_difference_ignores_exposure():
    rng = np.random.default_rng(8)
    real = rng.integers(20, 120, (50, 50, 3)).astype(np.uint8)
    mask = np.ones((50, 50), bool)
    darker = (real * 0.5).astype(np.uint8)
    same = colour_difference(real, darker, mask)
    other = colour_difference(real, real[:, :, ::-1].copy(), mask)
    assert same["mean"] < 2 and same["gain"] == pytest.approx(2.0, rel=0.05)
    assert other["pixel"] > 5 * same["pixel"] + 5
