"""ycb_tools.writer: written frames read back identically; bad frames are refused."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import scipy.io

from ycb_tools import YCBFormatError
from ycb_tools.frame import Frame
from ycb_tools.reader import YCBVideo
from ycb_tools.writer import encode_depth, encode_meta, frame_meta, write_frame

NAMES = ["data/0000/000001", "data/0000/000002", "data_syn/000000"]
K = np.array([[500.0, 0.0, 320.0], [0.0, 400.0, 240.0], [0.0, 0.0, 1.0]])


def _small_frame(**changes) -> Frame:
    """A 4x6 frame of one bowl (class 13) 2 m away, without centres, box or camera pose."""
    pose = np.hstack([np.eye(3), [[0.1], [-0.05], [2.0]]])
    label = np.zeros((4, 6), np.uint8)
    label[1:3, 2:5] = 13
    fields = {
        "name": "data_syn/000007",
        "rgb": np.full((4, 6, 3), (10, 20, 30), np.uint8),
        "depth": np.where(label > 0, 2.0, 0.25).astype(np.float32),
        "label": label,
        "K": K,
        "poses": {13: pose},
    }
    return Frame(**{**fields, **changes})


# ------------------------------------------------------------------ round trip of the sample


@pytest.mark.parametrize("name", NAMES)
def test_written_images_read_back_identical(ycb_sample_root: Path, written_root: Path, name):
    a, b = YCBVideo(ycb_sample_root).frame(name), YCBVideo(written_root).frame(name)
    assert a.name == b.name
    for key in ("rgb", "depth", "label", "K"):
        x, y = getattr(a, key), getattr(b, key)
        assert x.dtype == y.dtype and x.shape == y.shape, key
        np.testing.assert_array_equal(x, y, err_msg=key)


@pytest.mark.parametrize("name", NAMES)
def test_written_annotations_read_back_identical(ycb_sample_root: Path, written_root: Path, name):
    a, b = YCBVideo(ycb_sample_root).frame(name), YCBVideo(written_root).frame(name)
    assert list(a.poses) == list(b.poses)
    for c in a.poses:
        np.testing.assert_array_equal(a.poses[c], b.poses[c])
        np.testing.assert_array_equal(a.centers[c], b.centers[c])
    assert a.depth_factor == b.depth_factor
    assert a.boxes == b.boxes
    if a.camera_pose is None:
        assert b.camera_pose is None
    else:
        np.testing.assert_array_equal(a.camera_pose, b.camera_pose)


def test_writing_leaves_no_temporary_file(written_root: Path):
    leftovers = [p for p in written_root.rglob("*") if p.name.startswith(".")]
    assert leftovers == []


# ------------------------------------------------------------------ known answers, small frame


def test_write_frame_returns_the_prefix_and_writes_four_files(tmp_path: Path):
    prefix = write_frame(tmp_path, _small_frame())
    assert prefix == tmp_path / "data_syn" / "000007"
    written = sorted(p.name for p in (tmp_path / "data_syn").iterdir())
    assert written == [f"000007-{s}" for s in ("color.png", "depth.png", "label.png", "meta.mat")]


def test_depth_png_holds_depth_times_factor(tmp_path: Path):
    write_frame(tmp_path, _small_frame())
    raw = cv2.imread(str(tmp_path / "data_syn" / "000007-depth.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16
    assert sorted(np.unique(raw).tolist()) == [2500, 20000]  # 0.25 m and 2 m at 10000 / m
    assert (raw == 20000).sum() == 6


def test_colour_png_is_stored_bgr(tmp_path: Path):
    write_frame(tmp_path, _small_frame())
    bgr = cv2.imread(str(tmp_path / "data_syn" / "000007-color.png"))
    assert bgr[0, 0].tolist() == [30, 20, 10]


def test_meta_holds_the_pose_ids_and_projected_centre(tmp_path: Path):
    write_frame(tmp_path, _small_frame())
    meta = scipy.io.loadmat(str(tmp_path / "data_syn" / "000007-meta.mat"))
    assert meta["cls_indexes"].tolist() == [[13.0]]
    assert meta["poses"].shape == (3, 4, 1)
    np.testing.assert_array_equal(meta["poses"][:, 3, 0], [0.1, -0.05, 2.0])
    assert meta["factor_depth"].tolist() == [[10000.0]]
    # no centres given: u = 500 * 0.1 / 2 + 320, v = 400 * -0.05 / 2 + 240
    np.testing.assert_allclose(meta["center"], [[345.0, 230.0]])
    assert "rotation_translation_matrix" not in meta


def test_box_file_names_the_class(tmp_path: Path):
    write_frame(tmp_path, _small_frame(boxes={13: (1.0, 2.5, 3.0, 4.125)}))
    text = (tmp_path / "data_syn" / "000007-box.txt").read_text()
    assert text == "024_bowl 1.00 2.50 3.00 4.12\n"


def test_same_meta_gives_the_same_bytes():
    meta = frame_meta(_small_frame())
    first = encode_meta(meta)
    assert first == encode_meta(meta)
    assert first.startswith(b"MATLAB 5.0 MAT-file, written by ycb_tools")


def test_encode_depth_known_answer(tmp_path: Path):
    depth = np.array([[0.0, 0.25], [1.0, 6.5535]])
    encoded = encode_depth(depth, 10000.0, tmp_path / "d.png")
    assert encoded.dtype == np.uint16
    assert encoded.tolist() == [[0, 2500], [10000, 65535]]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -0.1])
def test_encode_depth_refuses_values_that_are_no_depth(tmp_path: Path, bad: float):
    with pytest.raises(YCBFormatError, match="depth has NaN, inf or negative values"):
        encode_depth(np.array([[1.0, bad]]), 10000.0, tmp_path / "d.png")


# ------------------------------------------------------------------ refused frames


def test_writer_refuses_depth_over_16_bits(ycb_sample_root: Path, tmp_path: Path):
    frame = YCBVideo(ycb_sample_root).frame(NAMES[0])
    frame.depth = frame.depth.copy()
    frame.depth[0, 0] = 7.0  # 70000 > 65535 at factor 10000
    with pytest.raises(YCBFormatError, match="does not fit 16 bits"):
        write_frame(tmp_path, frame)


def test_refused_depth_leaves_no_meta(ycb_sample_root: Path, tmp_path: Path):
    frame = YCBVideo(ycb_sample_root).frame(NAMES[0])
    frame.depth = frame.depth.copy()
    frame.depth[0, 0] = 7.0
    with pytest.raises(YCBFormatError):
        write_frame(tmp_path, frame)
    assert not any(tmp_path.rglob("*-meta.mat"))


def test_writer_refuses_class_ids_outside_the_classes(ycb_sample_root: Path, tmp_path: Path):
    frame = YCBVideo(ycb_sample_root).frame(NAMES[0])
    frame.poses[30] = frame.poses[8]
    with pytest.raises(YCBFormatError, match=r"class ids \[30\]"):
        write_frame(tmp_path, frame)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"rgb": np.zeros((4, 6, 3), np.float32)}, r"rgb must be \(4, 6, 3\) uint8"),
        ({"rgb": np.zeros((4, 5, 3), np.uint8)}, r"rgb must be \(4, 6, 3\) uint8, got \(4, 5, 3\)"),
        ({"label": np.zeros((4, 5), np.uint8)}, r"label must be \(4, 6\), got \(4, 5\)"),
        ({"poses": {}}, "frame has no object poses"),
    ],
    ids=["float rgb", "narrow rgb", "narrow label", "no poses"],
)
def test_writer_refuses_inconsistent_frames(tmp_path: Path, changes: dict, message: str):
    with pytest.raises(YCBFormatError, match=message) as info:
        write_frame(tmp_path, _small_frame(**changes))
    assert info.value.path == str(tmp_path / "data_syn" / "000007")
    assert not (tmp_path / "data_syn").exists()
