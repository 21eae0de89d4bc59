"""YCBVideo reads the real sample frames, and refuses bad files with a clear YCBFormatError."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import scipy.io

from ycb_tools import YCBFormatError, registry
from ycb_tools.reader import YCBVideo, normalize_frame_name, read_list, read_points_xyz

REAL = "data/0000/000001"
SYN = "data_syn/000000"


def test_reads_real_frame(ycb_sample_root: Path):
    frame = YCBVideo(ycb_sample_root).frame("0000/000001")
    assert frame.name == REAL
    assert frame.rgb.shape == (480, 640, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth.dtype == np.float32 and frame.label.dtype == np.uint8
    assert frame.class_ids == (8, 14, 21)
    np.testing.assert_allclose(frame.K, registry.CAMERAS["asus-uw"].K)
    assert frame.depth_factor == 10000.0
    raw = cv2.imread(str(ycb_sample_root / f"{REAL}-depth.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(frame.depth, raw.astype(np.float32) / 10000.0)
    assert 0.3 < np.median(frame.depth[frame.depth > 0]) < 2.0  # metres
    bgr = cv2.imread(str(ycb_sample_root / f"{REAL}-color.png"))
    np.testing.assert_array_equal(frame.rgb, bgr[..., ::-1])
    assert frame.camera_pose is not None and frame.camera_pose.shape == (3, 4)
    assert frame.boxes[8] == (185.27, 131.89, 324.51, 322.94)
    for c in frame.class_ids:
        R = frame.R(c)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-5)
        assert frame.mask(c).sum() > 1000


def test_reads_synthetic_frame(ycb_sample_root: Path):
    """RGBA colour, float 1xK cls_indexes, no box file and no camera pose."""
    frame = YCBVideo(ycb_sample_root).frame(SYN)
    assert frame.rgb.shape == (480, 640, 3)
    assert frame.class_ids == (20, 6, 2, 16, 8, 4)
    assert all(isinstance(c, int) for c in frame.class_ids)
    assert frame.boxes is None and frame.camera_pose is None
    assert set(np.unique(frame.label)) <= {0, *frame.class_ids}
    bgra = cv2.imread(str(ycb_sample_root / f"{SYN}-color.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(frame.rgb, bgra[..., 2::-1])


def test_lists_and_names(ycb_sample_root: Path, densefusion_lists: Path):
    assert normalize_frame_name("0048/000001") == "data/0048/000001"
    assert normalize_frame_name("./data_syn/000123-meta.mat") == "data_syn/000123"
    dataset = YCBVideo(ycb_sample_root)
    assert dataset.frame_names() == [REAL, "data/0000/000002", SYN]
    keyframes = dataset.image_set("keyframe")
    assert len(keyframes) == 2949 and keyframes[0] == "data/0048/000001"
    train = read_list(densefusion_lists / "train_data_list.txt")
    # 16,189 real + 80,000 synthetic; `wc -l` says 96,188 because the last line has no newline
    assert len(train) == 96189 and train[-1] == "data_syn/079999"
    assert sum(n.startswith("data_syn/") for n in train) == 80000
    assert dataset.class_names == registry.CLASS_NAMES
    points = dataset.model_points(13)
    assert points.shape in ((2620, 3), (2621, 3))


@pytest.fixture
def copy_root(ycb_sample_root: Path, tmp_path: Path):
    """A writable copy of the sample's real frame 000001 and the synthetic frame."""

    def make() -> Path:
        root = tmp_path / "root"
        (root / "data" / "0000").mkdir(parents=True)
        (root / "data_syn").mkdir()
        for f in (ycb_sample_root / "data" / "0000").glob("000001-*"):
            shutil.copy(f, root / "data" / "0000" / f.name)
        for f in (ycb_sample_root / "data_syn").glob("000000-*"):
            shutil.copy(f, root / "data_syn" / f.name)
        return root

    return make


def _edit_meta(path: Path, **changes):
    meta = {k: v for k, v in scipy.io.loadmat(str(path)).items() if not k.startswith("__")}
    for k, v in changes.items():
        if v is None:
            meta.pop(k)
        else:
            meta[k] = v
    scipy.io.savemat(str(path), meta)


def _not_rotation(path: Path) -> None:
    poses = scipy.io.loadmat(str(path))["poses"]
    poses[:, :3, 1] *= 1.5
    _edit_meta(path, poses=poses)


def _mirror(path: Path) -> None:
    poses = scipy.io.loadmat(str(path))["poses"]
    poses[:, 0, 0] *= -1
    _edit_meta(path, poses=poses)


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _small_label(path: Path) -> None:
    label = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(path), label[:240])


def _bad_label_id(path: Path) -> None:
    label = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    label[:10, :10] = 30
    cv2.imwrite(str(path), label)


def _gray_color(path: Path) -> None:
    cv2.imwrite(str(path), cv2.imread(str(path), cv2.IMREAD_GRAYSCALE))


def _float_depth(path: Path) -> None:
    depth = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(path), (depth // 256).astype(np.uint8))


CASES = {
    "missing color": ("-color.png", lambda p: p.unlink(), "000001-color.png: file is missing"),
    "truncated depth": ("-depth.png", _truncate, "000001-depth.png: truncated PNG"),
    "garbage label": ("-label.png", lambda p: p.write_bytes(b"junk"), "not a PNG file"),
    "meta without poses": ("-meta.mat", lambda p: _edit_meta(p, poses=None), "no 'poses'"),
    "meta without cls_indexes": (
        "-meta.mat",
        lambda p: _edit_meta(p, cls_indexes=None),
        "no 'cls_indexes'",
    ),
    "corrupt meta": ("-meta.mat", lambda p: p.write_bytes(b"MATLAB junk"), "unreadable MATLAB"),
    "class id 22": (
        "-meta.mat",
        lambda p: _edit_meta(p, cls_indexes=np.array([[8], [14], [22]])),
        "class ids [22] are outside 1..21",
    ),
    "not a rotation": ("-meta.mat", _not_rotation, "pose of class 14 is not a rotation"),
    "mirror pose": ("-meta.mat", _mirror, "pose of class 8 is not a rotation"),
    "singular K": (
        "-meta.mat",
        lambda p: _edit_meta(p, intrinsic_matrix=np.zeros((3, 3))),
        "positive focal lengths",
    ),
    "different sizes": ("-label.png", _small_label, "images of different sizes"),
    "unknown label id": ("-label.png", _bad_label_id, "class ids [30] outside 1..21"),
    "grayscale colour": ("-color.png", _gray_color, "must be 8-bit RGB or RGBA, got 1 channel"),
    "8-bit depth": ("-depth.png", _float_depth, "single-channel 16-bit PNG"),
    "bad box line": ("-box.txt", lambda p: p.write_text("009_gelatin_box 1 2\n"), "line 1"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_files_raise_clear_errors(copy_root, case: str):
    suffix, damage, expected = CASES[case]
    root = copy_root()
    path = root / "data" / "0000" / f"000001{suffix}"
    damage(path)
    with pytest.raises(YCBFormatError) as info:
        YCBVideo(root).frame("0000/000001")
    message = str(info.value)
    assert expected in message
    assert "000001" in message  # names the file


def test_missing_root_and_list(tmp_path: Path):
    with pytest.raises(YCBFormatError, match="not a folder"):
        YCBVideo(tmp_path / "nowhere")
    with pytest.raises(YCBFormatError, match="cannot read list file"):
        read_list(tmp_path / "missing.txt")
    (tmp_path / "empty.txt").write_text("\n# nothing\n")
    with pytest.raises(YCBFormatError, match="names no frames"):
        read_list(tmp_path / "empty.txt")


def test_bad_model_points(tmp_path: Path):
    (tmp_path / "models" / "024_bowl").mkdir(parents=True)
    path = tmp_path / "models" / "024_bowl" / "points.xyz"
    dataset = YCBVideo(tmp_path)
    with pytest.raises(YCBFormatError, match=r"points.xyz: cannot read points file \(file is"):
        dataset.model_points(13)
    path.write_text("1 2\n3 4\n")
    with pytest.raises(YCBFormatError, match="points.xyz"):
        YCBVideo(tmp_path).model_points(13)
    path.write_text("10 20 30\n")
    with pytest.raises(YCBFormatError, match="millimetres"):
        YCBVideo(tmp_path).model_points(13)


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("", "no points"),
        ("\n  \n", "no points"),
        ("0.1 0.2\n", "expected 3 numbers"),
        ("0.1 0.2 0.3 0.4\n", "expected 3 numbers"),
        ("0.1 0.2 zero\n", "not numbers"),
        ("0.1 0.2 nan\n", "non-finite"),
    ],
)
def test_bad_points_files_raise(tmp_path, text, problem):
    path = tmp_path / "points.xyz"
    path.write_text(text)
    with pytest.raises(YCBFormatError, match=problem) as err:
        read_points_xyz(path)
    assert err.value.path == str(path)


def test_unreadable_points_files_raise(tmp_path):
    with pytest.raises(YCBFormatError, match="cannot read") as err:
        read_points_xyz(tmp_path / "missing.xyz")
    assert "missing.xyz" in str(err.value)
    binary = tmp_path / "binary.xyz"
    binary.write_bytes(b"\xff\xfe\x00\x81" * 10)
    with pytest.raises(YCBFormatError, match="binary.xyz"):
        read_points_xyz(binary)


def test_read_points_xyz(tmp_path):
    path = tmp_path / "points.xyz"
    path.write_text("0.1 -0.2 0.3\n\n4e-2 0.5 0.6\n")
    points = read_points_xyz(path)
    assert points.dtype == np.float64
    np.testing.assert_array_equal(points, [[0.1, -0.2, 0.3], [0.04, 0.5, 0.6]])
