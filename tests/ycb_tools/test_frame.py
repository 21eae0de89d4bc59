"""ycb_tools.frame: the Frame accessors (class ids, shape, pose parts, masks) and defaults."""

from __future__ import annotations

import numpy as np
import pytest

from ycb_tools.frame import Frame


@pytest.fixture
def frame() -> Frame:
    """A 3x4 frame of class 5 (pose given first) and class 2; one pixel of class 5 has no depth."""
    label = np.array([[0, 5, 5, 0], [2, 5, 5, 0], [2, 2, 0, 0]], np.uint8)
    depth = np.where(label > 0, 0.8, 0.0).astype(np.float32)
    depth[0, 1] = 0.0
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    poses = {5: np.hstack([R, [[0.1], [0.2], [0.9]]]), 2: np.hstack([np.eye(3), [[0], [0], [1]]])}
    return Frame("data_syn/000003", np.zeros((3, 4, 3), np.uint8), depth, label, np.eye(3), poses)


def test_class_ids_keep_the_order_of_the_poses(frame: Frame):
    assert frame.class_ids == (5, 2)


def test_shape_is_height_width(frame: Frame):
    assert frame.shape == (3, 4)


def test_R_is_the_rotation_part(frame: Frame):
    np.testing.assert_array_equal(frame.R(5), [[0, -1, 0], [1, 0, 0], [0, 0, 1]])


def test_t_is_the_translation_part(frame: Frame):
    np.testing.assert_array_equal(frame.t(5), [0.1, 0.2, 0.9])
    np.testing.assert_array_equal(frame.t(2), [0.0, 0.0, 1.0])


def test_mask_is_the_labelled_pixels(frame: Frame):
    assert frame.mask(2).tolist() == [
        [False, False, False, False],
        [True, False, False, False],
        [True, True, False, False],
    ]


def test_valid_mask_leaves_out_pixels_without_depth(frame: Frame):
    assert frame.mask(5).sum() == 4
    assert frame.valid_mask(5).sum() == 3 and not frame.valid_mask(5)[0, 1]


def test_unknown_class_has_an_empty_mask(frame: Frame):
    assert not frame.mask(9).any()
    with pytest.raises(KeyError):
        frame.R(9)


def test_defaults(frame: Frame):
    assert frame.depth_factor == 10000.0
    assert frame.centers == {} and frame.camera_pose is None and frame.boxes is None
