"""ycb_tools.observation: input checks, crop box, colour jitter, observe_object and the
depth refinement's points."""

from __future__ import annotations

import numpy as np
import pytest

from ycb_tools.observation import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    adjust_mask,
    check_inputs,
    crop_box,
    fill_depth_holes,
    gate_depth,
    jitter_colors,
    observe_object,
    refinement_points,
)

K = np.array([[100.0, 0.0, 15.0], [0.0, 100.0, 10.0], [0.0, 0.0, 1.0]])


def _inputs(**changes) -> dict:
    """A 4x6 image at 1 m with a 2x3 mask, as check_inputs' keyword arguments."""
    mask = np.zeros((4, 6), bool)
    mask[1:3, 2:5] = True
    inputs = {
        "rgb": np.zeros((4, 6, 3), np.uint8),
        "depth": np.ones((4, 6)),
        "mask": mask,
        "K": K,
    }
    return {**inputs, **changes}


# ------------------------------------------------------------------ check_inputs


def test_check_inputs_returns_the_converted_arrays():
    rgb, depth, mask, K_out = check_inputs(**_inputs(mask=_inputs()["mask"].astype(np.uint8)))
    assert rgb.dtype == np.uint8
    assert depth.dtype == np.float32 and depth.tolist() == np.ones((4, 6)).tolist()
    assert mask.dtype == bool and int(mask.sum()) == 6
    assert K_out.dtype == np.float64
    np.testing.assert_array_equal(K_out, K)


def test_check_inputs_without_mask_checks_the_whole_image():
    assert check_inputs(**_inputs(mask=None))[2] is None


def test_check_inputs_accepts_a_list_K():
    K_out = check_inputs(**_inputs(K=K.tolist()))[3]
    assert isinstance(K_out, np.ndarray) and K_out.dtype == np.float64


_NAN_DEPTH = np.ones((4, 6))
_NAN_DEPTH[0, 0] = np.nan
_NEGATIVE_DEPTH = np.ones((4, 6))
_NEGATIVE_DEPTH[0, 0] = -0.5
_HOLE_IN_MASK = np.ones((4, 6))
_HOLE_IN_MASK[1:3, 2:5] = 0.0


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (
            {"rgb": np.zeros((4, 6, 3), np.float32)},
            "rgb must be (H, W, 3) uint8 RGB, got (4, 6, 3) float32",
        ),
        (
            {"rgb": np.zeros((4, 6, 4), np.uint8)},
            "rgb must be (H, W, 3) uint8 RGB, got (4, 6, 4) uint8",
        ),
        ({"rgb": np.zeros((4, 6), np.uint8)}, "rgb must be (H, W, 3) uint8 RGB, got (4, 6) uint8"),
        ({"depth": np.ones((4, 5))}, "depth must be (H, W) = (4, 6), got (4, 5)"),
        (
            {"depth": np.full((4, 6), 1000, np.uint16)},
            "depth must be float metres, got uint16: divide raw sensor values by the depth "
            "scale (units per metre)",
        ),
        ({"depth": _NAN_DEPTH}, "depth contains NaN or inf; use 0 for missing values"),
        ({"depth": _NEGATIVE_DEPTH}, "depth has negative values (min -0.5); use 0 for missing"),
        ({"mask": np.ones((3, 6), bool)}, "mask must be (H, W) = (4, 6), got (3, 6)"),
        ({"mask": np.zeros((4, 6), bool)}, "mask is empty"),
        (
            {"depth": np.full((4, 6), 1500.0)},
            "median valid depth inside the mask 1500 m is implausible (expected 0.05 to 20 m): "
            "millimetres or raw sensor units?; pass metres (raw values / depth scale)",
        ),
        (
            {"depth": _HOLE_IN_MASK},
            "depth is 0 everywhere inside the mask (no valid pixel); pass metres (raw values / "
            "depth scale)",
        ),
        ({"K": np.eye(2)}, "K must be a 3x3 intrinsic matrix, got shape (2, 2)"),
    ],
    ids=[
        "float rgb",
        "rgba",
        "gray",
        "depth shape",
        "raw depth",
        "nan depth",
        "negative depth",
        "mask shape",
        "empty mask",
        "millimetres",
        "hole in mask",
        "bad K",
    ],
)
def test_check_inputs_names_the_problem(changes: dict, message: str):
    with pytest.raises(ValueError) as info:
        check_inputs(**_inputs(**changes))
    assert str(info.value) == message


# ------------------------------------------------------------------ crop_box


def test_crop_box_rounds_the_sides_up_to_40():
    assert crop_box((100, 150, 200, 281), 480, 640) == (85, 165, 180, 300)


def test_crop_box_is_shifted_inside_the_image():
    assert crop_box((0, 30, 620, 640), 480, 640) == (0, 40, 600, 640)


def test_crop_box_is_clipped_to_the_image():
    assert crop_box((0, 480, 0, 640), 480, 640) == (0, 480, 0, 640)


def test_crop_box_of_one_pixel_is_40_wide():
    assert crop_box((100, 101, 200, 201), 480, 640) == (80, 120, 180, 220)


def test_crop_box_side_already_a_multiple_stays():
    assert crop_box((40, 120, 0, 40), 480, 640) == (40, 120, 0, 40)


# ------------------------------------------------------------------ jitter_colors


def test_jitter_of_a_gray_image_is_its_brightness_factor():
    """Contrast, saturation and hue leave a uniform gray image; brightness scales it."""
    gray = np.full((8, 8, 3), 100, np.uint8)
    out = jitter_colors(gray, np.random.default_rng(0))
    brightness = np.random.default_rng(0).uniform(0.8, 1.2)  # the first draw
    assert out.shape == (8, 8, 3) and out.dtype == np.uint8
    assert np.unique(out).tolist() == [int(np.float32(100.0) * np.float32(brightness))]


def test_jitter_is_determined_by_the_generator():
    rgb = np.random.default_rng(1).integers(0, 256, (16, 16, 3), dtype=np.uint8)
    a = jitter_colors(rgb, np.random.default_rng(5))
    np.testing.assert_array_equal(a, jitter_colors(rgb, np.random.default_rng(5)))
    assert not np.array_equal(a, jitter_colors(rgb, np.random.default_rng(6)))


def test_jitter_keeps_colours_close():
    rgb = np.random.default_rng(1).integers(40, 216, (16, 16, 3), dtype=np.uint8)
    out = jitter_colors(rgb, np.random.default_rng(2)).astype(int)
    assert 0 < np.abs(out - rgb).mean() < 60


# ------------------------------------------------------------------ observe_object


def _scene(valid: int = 50):
    """A 20x30 image: red, depth 1 m in a 5x10 mask at rows 5-9, columns 10-19 (``valid`` of
    its pixels with depth), 0.5 m elsewhere."""
    rgb = np.zeros((20, 30, 3), np.uint8)
    rgb[..., 0] = 255
    depth = np.full((20, 30), 0.5, np.float32)
    mask = np.zeros((20, 30), bool)
    mask[5:10, 10:20] = True
    depth[mask] = 1.0
    depth[np.nonzero(mask)[0][valid:], np.nonzero(mask)[1][valid:]] = 0.0
    return rgb, depth, mask


def _observe(num_points: int = 50, valid: int = 50, **kwargs):
    rgb, depth, mask = _scene(valid)
    return observe_object(rgb, depth, K, mask, num_points, 8, np.random.default_rng(0), **kwargs)


def test_observed_points_are_the_backprojected_mask_pixels():
    obs = _observe()
    assert sorted(zip(obs.rows.tolist(), obs.cols.tolist(), strict=True)) == [
        (r, c) for r in range(5, 10) for c in range(10, 20)
    ]
    np.testing.assert_allclose(obs.points[:, 2], 1.0)
    # x = (u - cx) z / fx, y = (v - cy) z / fy
    np.testing.assert_allclose(obs.points[:, 0], (obs.cols - 15.0) / 100.0)
    np.testing.assert_allclose(obs.points[:, 1], (obs.rows - 10.0) / 100.0)


def test_too_few_points_are_wrap_padded():
    obs = _observe(num_points=120)
    assert obs.points.shape == (120, 3)
    np.testing.assert_array_equal(obs.rows[50:100], obs.rows[:50])
    np.testing.assert_array_equal(obs.cols[100:], obs.cols[:20])


def test_observe_box_is_the_crop_box_of_the_mask():
    # rows 5-10 and columns 10-20 rounded to 40 px, clipped to the 20x30 image
    assert _observe().box == (0, 20, 0, 30)


def test_choose_indexes_the_resized_crop():
    obs = _observe()
    expected = (obs.rows * 8 // 20) * 8 + obs.cols * 8 // 30
    assert obs.choose.dtype == np.int64
    np.testing.assert_array_equal(obs.choose, expected)


def test_crop_is_imagenet_normalised():
    obs = _observe()
    assert obs.img.shape == (3, 8, 8) and obs.img.dtype == np.float32
    expected = (np.array([1.0, 0.0, 0.0], np.float32) - IMAGENET_MEAN) / IMAGENET_STD
    np.testing.assert_allclose(obs.img[:, 3, 4], expected, rtol=1e-6)


def test_fewer_valid_points_than_min_points_raise():
    with pytest.raises(ValueError) as info:
        _observe(valid=49)
    assert str(info.value) == "49 valid depth points in the mask, fewer than 50"


def test_pixels_without_depth_are_not_sampled():
    obs = _observe(num_points=40, valid=40, min_points=40)
    assert len(set(zip(obs.rows.tolist(), obs.cols.tolist(), strict=True))) == 40
    assert (obs.points[:, 2] == 1.0).all()


def test_jitter_changes_only_the_crop():
    plain, jittered = _observe(), _observe(jitter=True)
    np.testing.assert_array_equal(plain.points, jittered.points)
    assert not np.array_equal(plain.img, jittered.img)


def test_the_depth_gate_keeps_the_points_near_the_median():
    depth = np.full((40, 40), 0.8)
    depth[:, :4] = 1.4  # background depth inside the mask along one edge
    depth[0, 10] = 0.0
    mask = np.zeros((40, 40), bool)
    mask[:, :20] = True
    gated = gate_depth(depth, mask, 0.1)
    assert gated[:, 4:20].sum() == 16 * 40 - 1 and not gated[:, :4].any() and not gated[0, 10]
    assert (gate_depth(depth, mask, 0.0) == (mask & (depth > 0))).all()


def test_observe_object_samples_inside_the_gate_unless_too_few_remain():
    rng = np.random.default_rng(0)
    rgb = np.zeros((40, 40, 3), np.uint8)
    depth = np.full((40, 40), 0.8)
    depth[:, :4] = 1.4
    mask = np.zeros((40, 40), bool)
    mask[:, :20] = True
    Kq = np.array([[100.0, 0, 20], [0, 100.0, 20], [0, 0, 1]])
    plain = observe_object(rgb, depth, Kq, mask, 500, 32, rng, depth_gate=0.0)
    gated = observe_object(rgb, depth, Kq, mask, 500, 32, rng, depth_gate=0.1)
    assert plain.points[:, 2].max() == pytest.approx(1.4) and gated.points[:, 2].max() < 0.81
    # a gate that would leave fewer than min_points keeps them all
    few = observe_object(rgb, depth, Kq, mask, 500, 32, rng, min_points=700, depth_gate=0.1)
    assert few.points[:, 2].max() == pytest.approx(1.4)


# ------------------------------------------------------------------ depth holes


def _rod(hole_from: int = 30):
    """A 40x40 depth image: a vertical rod (columns 18-21) whose depth grows 1 mm a row from
    0.8 m, the rows from ``hole_from`` on without depth (a dark cap); behind it a wall at 1.5 m
    with a hole of its own."""
    depth = np.full((40, 40), 1.5)
    depth[0:5, 0:5] = 0.0
    mask = np.zeros((40, 40), bool)
    mask[:, 18:22] = True
    depth[:, 18:22] = (0.8 + 0.001 * np.arange(40))[:, None]
    depth[hole_from:, 18:22] = 0.0
    return depth, mask


def test_holes_in_the_mask_take_the_depth_of_the_nearest_valid_pixel():
    depth, mask = _rod()
    before = depth.copy()
    filled = fill_depth_holes(depth, mask)
    np.testing.assert_array_equal(depth, before)  # the input is left alone
    assert filled.dtype == np.float32 and (filled[mask] > 0).all()
    np.testing.assert_allclose(filled[30:, 18:22], np.float32(0.8 + 0.029), atol=1e-7)
    np.testing.assert_array_equal(filled[~mask], before[~mask].astype(np.float32))
    assert (filled[0:5, 0:5] == 0).all()  # holes outside the mask stay holes
    # a pixel is filled from its own nearest valid pixel: a hole in the middle of the rod
    depth[10, 19] = 0.0
    assert fill_depth_holes(depth, mask)[10, 19] == pytest.approx(0.8 + 0.001 * 9, abs=1.1e-3)


def test_a_mask_without_holes_or_without_depth_is_left_as_it_is():
    depth, mask = _rod(hole_from=40)
    np.testing.assert_array_equal(fill_depth_holes(depth, mask), depth.astype(np.float32))
    empty = np.zeros_like(mask)
    np.testing.assert_array_equal(fill_depth_holes(depth, empty), depth.astype(np.float32))
    np.testing.assert_array_equal(
        fill_depth_holes(np.zeros((40, 40)), mask), np.zeros((40, 40), np.float32)
    )


def test_refinement_points_cover_the_rod_where_its_depth_is_missing():
    """The filled points reach the rod's far end (row 39: y = 0.29 * z at 100 px focal
    length and principal point row 10); without filling they stop at row 29."""
    depth, mask = _rod()
    Kq = np.array([[100.0, 0, 20], [0, 100.0, 10], [0, 0, 1]])
    rng = np.random.default_rng(0)
    filled = refinement_points(depth, Kq, mask, 400, rng, depth_gate=0.15)
    valid = refinement_points(depth, Kq, mask, 400, rng, depth_gate=0.15, fill_holes=False)
    assert filled.shape == valid.shape == (400, 3) and filled.dtype == np.float64
    rows_f = filled[:, 1] / filled[:, 2] * 100 + 10
    rows_v = valid[:, 1] / valid[:, 2] * 100 + 10
    assert rows_f.max() == pytest.approx(39) and rows_v.max() == pytest.approx(29)
    assert len(np.unique(valid, axis=0)) == 120  # 120 valid pixels, wrap-padded to 400
    assert (np.abs(filled[:, 2] - 0.8) < 0.04).all()


def test_refinement_points_gate_far_depth_and_refuse_an_empty_mask():
    depth, mask = _rod(hole_from=40)
    depth[:, 18] = 1.5  # the wall's depth along the mask's edge
    Kq = np.array([[100.0, 0, 20], [0, 100.0, 10], [0, 0, 1]])
    rng = np.random.default_rng(0)
    assert refinement_points(depth, Kq, mask, 200, rng, depth_gate=0.15)[:, 2].max() < 0.85
    assert refinement_points(depth, Kq, mask, 200, rng)[:, 2].max() == pytest.approx(1.5)
    with pytest.raises(ValueError, match="no valid depth in the mask"):
        refinement_points(np.zeros((40, 40)), Kq, mask, 200, rng)


def test_adjust_mask_erodes_and_dilates_by_whole_pixels():
    mask = np.zeros((20, 20), bool)
    mask[5:15, 6:12] = True
    assert adjust_mask(mask, 0).sum() == 60 and adjust_mask(mask, 0) is not mask
    eroded, dilated = adjust_mask(mask, -2), adjust_mask(mask, 1)
    assert eroded.sum() == 6 * 2 and eroded[7:13, 8:10].all()
    assert dilated.sum() == 12 * 8 and dilated[4:16, 5:13].all()
    assert not adjust_mask(mask, -3).any()
    with pytest.raises(ValueError, match=r"mask must be \(H, W\)"):
        adjust_mask(np.zeros((2, 2, 2), bool), 1)
