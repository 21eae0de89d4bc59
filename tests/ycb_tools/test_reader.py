"""ycb_tools.reader: YCBVideo and the file readers of the commands read the sample frames and
refuse bad files clearly."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import scipy.io

from ycb_tools import YCBFormatError, registry
from ycb_tools.frame import Frame
from ycb_tools.reader import (
    YCBVideo,
    normalize_frame_name,
    read_color,
    read_depth,
    read_intrinsics,
    read_list,
    read_mask,
    read_points_xyz,
)

REAL = "data/0000/000001"
SYN = "data_syn/000000"


@pytest.fixture(scope="module")
def real(ycb_sample_root: Path) -> Frame:
    return YCBVideo(ycb_sample_root).frame("0000/000001")


@pytest.fixture(scope="module")
def synthetic(ycb_sample_root: Path) -> Frame:
    return YCBVideo(ycb_sample_root).frame(SYN)


def test_real_frame_name_is_normalised(real: Frame):
    assert real.name == REAL


def test_real_frame_arrays(real: Frame):
    assert real.rgb.shape == (480, 640, 3) and real.rgb.dtype == np.uint8
    assert real.depth.dtype == np.float32 and real.label.dtype == np.uint8


def test_real_frame_classes(real: Frame):
    assert real.class_ids == (8, 14, 21)


def test_real_frame_intrinsics_and_depth_factor(real: Frame):
    np.testing.assert_allclose(real.K, registry.CAMERAS["asus-uw"].K)
    assert real.depth_factor == 10000.0


def test_real_frame_depth_is_the_png_over_the_factor(real: Frame, ycb_sample_root: Path):
    raw = cv2.imread(str(ycb_sample_root / f"{REAL}-depth.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(real.depth, raw.astype(np.float32) / 10000.0)
    assert 0.3 < np.median(real.depth[real.depth > 0]) < 2.0  # metres


def test_real_frame_colour_is_rgb(real: Frame, ycb_sample_root: Path):
    bgr = cv2.imread(str(ycb_sample_root / f"{REAL}-color.png"))
    np.testing.assert_array_equal(real.rgb, bgr[..., ::-1])


def test_real_frame_camera_pose_and_boxes(real: Frame):
    assert real.camera_pose is not None and real.camera_pose.shape == (3, 4)
    assert real.boxes[8] == (185.27, 131.89, 324.51, 322.94)


def test_real_frame_poses_are_rotations_with_masks(real: Frame):
    for c in real.class_ids:
        R = real.R(c)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-5)
        assert real.mask(c).sum() > 1000


def test_synthetic_frame_classes_from_float_cls_indexes(synthetic: Frame):
    """RGBA colour, float 1xK cls_indexes, no box file and no camera pose."""
    assert synthetic.rgb.shape == (480, 640, 3)
    assert synthetic.class_ids == (20, 6, 2, 16, 8, 4)
    assert all(isinstance(c, int) for c in synthetic.class_ids)


def test_synthetic_frame_has_no_boxes_or_camera_pose(synthetic: Frame):
    assert synthetic.boxes is None and synthetic.camera_pose is None


def test_synthetic_frame_labels_are_its_classes(synthetic: Frame):
    assert set(np.unique(synthetic.label)) <= {0, *synthetic.class_ids}


def test_synthetic_rgba_colour_loses_its_alpha(synthetic: Frame, ycb_sample_root: Path):
    bgra = cv2.imread(str(ycb_sample_root / f"{SYN}-color.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(synthetic.rgb, bgra[..., 2::-1])


@pytest.mark.parametrize(
    ("name", "normalised"),
    [
        ("0048/000001", "data/0048/000001"),
        ("./data_syn/000123-meta.mat", "data_syn/000123"),
        ("data/0000/000002", "data/0000/000002"),
    ],
)
def test_normalize_frame_name(name: str, normalised: str):
    assert normalize_frame_name(name) == normalised


def test_frame_names_are_found_and_sorted(ycb_sample_root: Path):
    assert YCBVideo(ycb_sample_root).frame_names() == [REAL, "data/0000/000002", SYN]


def test_keyframe_image_set(ycb_sample_root: Path):
    keyframes = YCBVideo(ycb_sample_root).image_set("keyframe")
    assert len(keyframes) == 2949 and keyframes[0] == "data/0048/000001"


def test_densefusion_train_list(densefusion_lists: Path):
    train = read_list(densefusion_lists / "train_data_list.txt")
    # 16,189 real + 80,000 synthetic; `wc -l` says 96,188 because the last line has no newline
    assert len(train) == 96189 and train[-1] == "data_syn/079999"
    assert sum(n.startswith("data_syn/") for n in train) == 80000


def test_class_names_default_to_the_registry(ycb_sample_root: Path):
    assert YCBVideo(ycb_sample_root).class_names == registry.CLASS_NAMES


def test_model_points_of_the_sample(ycb_sample_root: Path):
    points = YCBVideo(ycb_sample_root).model_points(13)
    assert points.shape in ((2620, 3), (2621, 3))


def test_read_list_skips_blank_lines_and_comments(tmp_path: Path):
    (tmp_path / "list.txt").write_text("0000/000001\n\n# a comment\ndata_syn/000000\n")
    assert read_list(tmp_path / "list.txt") == ["data/0000/000001", "data_syn/000000"]


def test_class_names_from_classes_txt(tmp_path: Path):
    (tmp_path / "image_sets").mkdir()
    (tmp_path / "image_sets" / "classes.txt").write_text("box\n\ncan\n")
    dataset = YCBVideo(tmp_path)
    assert dataset.class_names == ("box", "can") and dataset.num_classes == 2


def test_missing_frame_raises(ycb_sample_root: Path):
    with pytest.raises(YCBFormatError, match="no such frame") as info:
        YCBVideo(ycb_sample_root).frame("0000/000099")
    assert info.value.path == str(ycb_sample_root / "data" / "0000" / "000099")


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
    "meta without poses": (
        "-meta.mat",
        lambda p: _edit_meta(p, poses=None),
        "000001-meta.mat: meta has no 'poses'",
    ),
    "meta without cls_indexes": (
        "-meta.mat",
        lambda p: _edit_meta(p, cls_indexes=None),
        "000001-meta.mat: meta has no 'cls_indexes'",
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
    assert expected in message and "\n" not in message.strip()
    assert "000001" in message  # names the file


DAMAGED_ELSEWHERE = [  # the other damages of conftest.DAMAGES are cases of CASES above
    "truncated colour PNG",
    "missing depth PNG",
    "grayscale + alpha colour",
    "classes.txt of 3 classes",
    "all-zero depth",
    "factor_depth 1",
    "meta without intrinsic_matrix",
    "meta without factor_depth",
]


@pytest.mark.parametrize("damaged_frame", DAMAGED_ELSEWHERE, indirect=True)
def test_damaged_frames_raise_one_line_naming_the_file(damaged_frame, refused):
    root, expected = damaged_frame
    refused(YCBFormatError, lambda: YCBVideo(root).frame("0000/000001"), expected)


def test_missing_root(tmp_path: Path):
    with pytest.raises(YCBFormatError, match="not a folder"):
        YCBVideo(tmp_path / "nowhere")


def test_missing_list(tmp_path: Path):
    with pytest.raises(YCBFormatError, match="cannot read list file"):
        read_list(tmp_path / "missing.txt")


def test_empty_list(tmp_path: Path):
    (tmp_path / "empty.txt").write_text("\n# nothing\n")
    with pytest.raises(YCBFormatError, match="names no frames"):
        read_list(tmp_path / "empty.txt")


@pytest.fixture
def bowl_points(tmp_path: Path) -> Path:
    """Where the bowl's (class 13) points.xyz of a root at tmp_path goes (not written)."""
    (tmp_path / "models" / "024_bowl").mkdir(parents=True)
    return tmp_path / "models" / "024_bowl" / "points.xyz"


def test_missing_model_points(tmp_path: Path, bowl_points: Path):
    with pytest.raises(YCBFormatError, match=r"points.xyz: cannot read points file \(file is"):
        YCBVideo(tmp_path).model_points(13)


def test_model_points_with_two_numbers(tmp_path: Path, bowl_points: Path):
    bowl_points.write_text("1 2\n3 4\n")
    with pytest.raises(YCBFormatError, match="points.xyz"):
        YCBVideo(tmp_path).model_points(13)


def test_model_points_in_millimetres(tmp_path: Path, bowl_points: Path):
    bowl_points.write_text("10 20 30\n")
    with pytest.raises(YCBFormatError, match="millimetres"):
        YCBVideo(tmp_path).model_points(13)


def test_model_points_of_an_unknown_class(tmp_path: Path):
    with pytest.raises(ValueError, match="class id 22 is outside 1..21"):
        YCBVideo(tmp_path).model_points(22)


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


def test_missing_points_file_raises(tmp_path):
    with pytest.raises(YCBFormatError, match="cannot read") as err:
        read_points_xyz(tmp_path / "missing.xyz")
    assert "missing.xyz" in str(err.value)


def test_binary_points_file_raises(tmp_path):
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


# ------------------------------------------------------------ the file readers of the commands


@pytest.mark.parametrize("damage", ["missing", "truncated"])
@pytest.mark.parametrize("reader", ["read_color", "read_depth", "read_mask"])
def test_missing_or_truncated_png_in_readers(bad_files, refused, tmp_path, reader, damage):
    name = {"read_color": "rgb", "read_depth": "depth", "read_mask": "mask"}[reader]
    path = tmp_path / "none.png" if damage == "missing" else bad_files.truncated[name]
    call = {
        "read_color": lambda: read_color(path),
        "read_depth": lambda: read_depth(path, 1000.0),
        "read_mask": lambda: read_mask(path),
    }[reader]
    problem = "file is missing" if damage == "missing" else "truncated PNG (no IEND chunk)"
    refused(YCBFormatError, call, str(path), problem)


@pytest.mark.parametrize(
    ("case", "scale", "problem"),
    [
        ("8-bit PNG", 1000.0, "depth must be 16-bit"),
        ("all-zero PNG", 1000.0, "depth is 0 everywhere"),
        ("millimetres at scale 1", 1.0, "m is implausible (expected 0.05 to 20 m)"),
        ("millimetres at scale 1e6", 1e6, "m is implausible (expected 0.05 to 20 m)"),
    ],
)
def test_bad_depth_files_in_read_depth(bad_files, refused, case, scale, problem):
    path = {"8-bit PNG": bad_files.depth8, "all-zero PNG": bad_files.depth_zero}.get(
        case, bad_files.depth
    )
    message = refused(YCBFormatError, lambda: read_depth(path, scale), str(path), problem)
    if "implausible" in problem:  # says what to check
        assert f"at depth scale {scale:g}" in message and "is the depth scale right?" in message


def test_depth_scale_must_be_a_positive_number(bad_files, refused):
    for scale in (0.0, -1.0, float("nan"), float("inf")):
        refused(
            ValueError, lambda s=scale: read_depth(bad_files.depth, s), "depth scale must be > 0"
        )


def test_unusable_colour_files_in_read_color(bad_colour_file, refused):
    path, problem = bad_colour_file
    refused(
        YCBFormatError, lambda: read_color(path), str(path), "must be 8-bit RGB or RGBA", problem
    )


def test_rgba_colour_is_read_without_its_alpha(bad_files):
    np.testing.assert_array_equal(read_color(bad_files.rgba), read_color(bad_files.rgb))


def test_bad_intrinsics_files_in_read_intrinsics(bad_intrinsics_file, refused):
    path, problem = bad_intrinsics_file
    refused(YCBFormatError, lambda: read_intrinsics(path), str(path), problem)


def test_missing_intrinsics_file_in_read_intrinsics(tmp_path, refused):
    path = tmp_path / "no_K.json"
    refused(YCBFormatError, lambda: read_intrinsics(path), str(path), "file is missing")


# ------------------------------------------------------------------ symmetry tables


def test_a_root_s_own_symmetry_table_comes_before_the_registry(tmp_path):
    from ycb_tools.reader import SYMMETRY_TABLE, YCBVideo

    (tmp_path / "image_sets").mkdir()
    (tmp_path / "image_sets" / "classes.txt").write_text("024_bowl\nmy_cup\nmy_other\n")
    entry = {"reflections": [{"point": [0, 0, 0.01], "normal": [0, 2, 0]}],
             "rotations": [{"point": [0, 0, 0], "axis": [0, 0, 1], "order": 4}]}  # fmt: skip
    (tmp_path / SYMMETRY_TABLE).write_text(json.dumps({"objects": {"my_cup": entry}}))
    dataset = YCBVideo(tmp_path)
    bowl = dataset.symmetries(1)
    assert bowl is not None
    np.testing.assert_array_equal(
        bowl.rotation_orders, registry.symmetries("024_bowl").rotation_orders
    )
    cup = dataset.symmetries(2)
    assert cup is not None and cup.num_reflections == 1 and cup.rotation_orders.tolist() == [4]
    np.testing.assert_allclose(cup.reflection_normals, [[0, 1, 0]])  # made unit
    assert dataset.symmetries(3) is None
    with pytest.raises(ValueError, match="outside 1..3"):
        dataset.symmetries(4)


BAD_TABLES = ["{", "{}", '{"objects": {"a": {"reflections": 3}}}']


@pytest.mark.parametrize("text", BAD_TABLES)
def test_a_bad_symmetry_table_is_named(tmp_path, text):
    from ycb_tools.reader import YCBVideo, read_symmetry_table

    path = tmp_path / "symmetries.json"
    path.write_text(text)
    with pytest.raises(YCBFormatError, match="not a symmetry table") as e:
        read_symmetry_table(path)
    assert str(path) in str(e.value)
    with pytest.raises(YCBFormatError):
        YCBVideo(tmp_path).symmetries(1)
    with pytest.raises(YCBFormatError, match="cannot read symmetry table"):
        read_symmetry_table(tmp_path / "none.json")
