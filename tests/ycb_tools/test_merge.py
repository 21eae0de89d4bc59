"""ycb_tools.merge: a YCB-Video root of links to several roots, its lists, and ``ycb-tools
merge``; one test merges the real development frames of the shared data."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ycb_tools.cli import main
from ycb_tools.errors import YCBFormatError
from ycb_tools.merge import MARKER, list_name, merge_roots
from ycb_tools.reader import YCBVideo, normalize_frame_name, read_list

FILES = ("-color.png", "-depth.png", "-label.png", "-meta.mat")


def _frame(root: Path, prefix: str, files=FILES, content: str = "") -> None:
    """Tiny fake files of one frame (``prefix`` e.g. ``data/0000/000001``)."""
    for suffix in files:
        path = root / f"{prefix}{suffix}"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(f"{prefix}{suffix}{content}")


def _model(root: Path, name: str, text: str = "0 0 0\n") -> None:
    (root / "models" / name).mkdir(parents=True, exist_ok=True)
    (root / "models" / name / "points.xyz").write_text(text)


@pytest.fixture
def two_roots(tmp_path: Path) -> tuple[Path, Path]:
    """``a``: video 0000 frames 1 and 2 (frame 2 without a meta), a synthetic frame, classes,
    cameras and models mug and brick; ``b``: video 0000 frame 3, video 0001 frame 1, the same
    frame 1 of 0000 (same bytes), classes and models mug (other points) and bowl."""
    a, b = tmp_path / "a", tmp_path / "b"
    _frame(a, "data/0000/000001", (*FILES, "-box.txt"))
    _frame(a, "data/0000/000002", FILES[:3])
    _frame(a, "data_syn/000000")
    (a / "image_sets").mkdir()
    (a / "image_sets" / "classes.txt").write_text("025_mug\n061_foam_brick\n024_bowl\n")
    (a / "cameras").mkdir()
    (a / "cameras" / "asus-uw.json").write_text("{}")
    _model(a, "025_mug")
    _model(a, "061_foam_brick")
    _frame(b, "data/0000/000003")
    _frame(b, "data/0001/000001")
    _frame(b, "data/0000/000001", FILES[:1])
    (b / "image_sets").mkdir()
    (b / "image_sets" / "classes.txt").write_text("025_mug\n061_foam_brick\n024_bowl\n")
    _model(b, "025_mug", "1 1 1\n")
    (b / "models" / "025_mug" / "points.xyz").unlink()  # only a's points are compared
    _model(b, "024_bowl")
    return a, b


def _links(out: Path) -> dict[str, str]:
    """Relative path -> target of every link under ``out``."""
    found = {}
    for folder, dirs, files in os.walk(out):
        for name in dirs + files:
            path = Path(folder) / name
            if path.is_symlink():
                found[path.relative_to(out).as_posix()] = os.readlink(path)
    return found


# ------------------------------------------------------------------ the merged root


def test_frames_of_both_roots_are_linked_file_by_file(two_roots, tmp_path: Path):
    a, b = two_roots
    out = tmp_path / "out"
    merge_roots([a, b], out)
    links = _links(out)
    assert not (out / "data").is_symlink() and not (out / "data" / "0000").is_symlink()
    assert links["data/0000/000001-color.png"] == str(a / "data/0000/000001-color.png")
    assert links["data/0000/000001-box.txt"] == str(a / "data/0000/000001-box.txt")
    assert links["data/0000/000003-meta.mat"] == str(b / "data/0000/000003-meta.mat")
    assert links["data/0001/000001-depth.png"] == str(b / "data/0001/000001-depth.png")
    assert links["data_syn/000000-label.png"] == str(a / "data_syn/000000-label.png")
    assert (out / "data/0000/000003-color.png").read_text() == "data/0000/000003-color.png"


def test_links_have_absolute_targets(two_roots, tmp_path: Path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    merge_roots([Path("a"), Path("b")], Path("out"))
    targets = _links(tmp_path / "out").values()
    assert targets and all(Path(t).is_absolute() and Path(t).exists() for t in targets)


def test_models_cameras_and_classes_come_from_the_first_root_with_each(two_roots, tmp_path):
    a, b = two_roots
    out = tmp_path / "out"
    merge_roots([a, b], out)
    links = _links(out)
    assert links["models/025_mug"] == str(a / "models/025_mug")  # in both: the first
    assert links["models/061_foam_brick"] == str(a / "models/061_foam_brick")
    assert links["models/024_bowl"] == str(b / "models/024_bowl")  # only in b
    assert links["cameras"] == str(a / "cameras")
    assert links["image_sets/classes.txt"] == str(a / "image_sets/classes.txt")
    assert YCBVideo(out).class_names == ("025_mug", "061_foam_brick", "024_bowl")
    np.testing.assert_array_equal(YCBVideo(out).model_points(3), [[0, 0, 0]])


def test_frames_and_real_lists(two_roots, tmp_path: Path):
    a, b = two_roots
    result = merge_roots([a, b], tmp_path / "out")
    frames = ["0000/000001", "0000/000003", "0001/000001", "data_syn/000000"]  # 000002: no meta
    assert (result.out / "image_sets/frames.txt").read_text() == "".join(f"{n}\n" for n in frames)
    assert result.real_file.read_text() == "0000/000001\n0000/000003\n0001/000001\n"
    assert result.frames == tuple(frames) and result.real == tuple(frames[:3])
    assert read_list(result.frames_file) == [normalize_frame_name(n) for n in frames]
    assert (result.out / MARKER).read_text() == f"{a}\n{b}\n"


def test_list_names_are_those_the_reader_takes():
    assert list_name("data/0048/000001") == "0048/000001"
    assert list_name("data_syn/000000") == "data_syn/000000"
    assert list_name("data/scene/000001") == "data/scene/000001"  # not a video number
    for prefix in ("data/0048/000001", "data_syn/000000", "data/scene/000001"):
        assert normalize_frame_name(list_name(prefix)) == prefix


# ------------------------------------------------------------------ conflicts


def test_a_path_of_two_roots_with_other_bytes_names_both_files(two_roots, tmp_path: Path):
    a, b = two_roots
    (b / "data/0000/000001-color.png").write_text("other bytes")
    with pytest.raises(YCBFormatError) as info:
        merge_roots([a, b], tmp_path / "out")
    message = str(info.value)
    assert str(a / "data/0000/000001-color.png") in message
    assert str(b / "data/0000/000001-color.png") in message
    assert "differs" in message
    assert not (tmp_path / "out").exists()  # nothing written


def test_model_files_of_two_roots_with_other_bytes(two_roots, tmp_path: Path):
    a, b = two_roots
    _model(b, "025_mug", "1 1 1\n")
    with pytest.raises(YCBFormatError, match="differs") as info:
        merge_roots([a, b], tmp_path / "out")
    assert str(a / "models/025_mug/points.xyz") in str(info.value)
    assert str(b / "models/025_mug/points.xyz") in str(info.value)


def test_classes_of_two_roots_with_other_bytes(two_roots, tmp_path: Path):
    a, b = two_roots
    (b / "image_sets" / "classes.txt").write_text("box\ncan\n")
    with pytest.raises(YCBFormatError, match="classes.txt"):
        merge_roots([a, b], tmp_path / "out")


def test_a_missing_root_is_named(two_roots, tmp_path: Path):
    with pytest.raises(YCBFormatError, match="nowhere: dataset root is not a folder"):
        merge_roots([two_roots[0], tmp_path / "nowhere"], tmp_path / "out")


def test_a_folder_that_is_no_ycb_root(two_roots, tmp_path: Path):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(YCBFormatError, match="empty: not a YCB-Video root"):
        merge_roots([two_roots[0], empty], tmp_path / "out")


def test_roots_without_any_meta(tmp_path: Path):
    _frame(tmp_path / "a", "data/0000/000001", FILES[:3])
    with pytest.raises(YCBFormatError, match="no frame with a -meta.mat"):
        merge_roots([tmp_path / "a"], tmp_path / "out")


def test_out_inside_a_root_is_refused(two_roots):
    a, b = two_roots
    with pytest.raises(YCBFormatError, match="must lie outside the root"):
        merge_roots([a, b], a / "merged")


# ------------------------------------------------------------------ merging again


def test_merging_again_is_idempotent(two_roots, tmp_path: Path):
    a, b = two_roots
    out = tmp_path / "out"
    first = merge_roots([a, b], out)
    links, lists = _links(out), first.frames_file.read_text()
    again = merge_roots([a, b], out)
    assert _links(out) == links and again.frames_file.read_text() == lists
    assert (again.frames, again.real, again.links, again.removed) == (
        first.frames, first.real, first.links, 0
    )  # fmt: skip
    assert not list(out.rglob("*.tmp"))


def test_merging_again_replaces_links_and_removes_stale_ones(two_roots, tmp_path: Path):
    a, b = two_roots
    out = tmp_path / "out"
    merge_roots([a, b], out)
    result = merge_roots([b, a], out)  # b first now: b's copy of 0000/000001-color.png
    links = _links(out)
    assert links["data/0000/000001-color.png"] == str(b / "data/0000/000001-color.png")
    assert links["models/025_mug"] == str(b / "models/025_mug")
    assert result.removed == 0
    result = merge_roots([b], out)
    links = _links(out)
    assert result.removed > 0 and all(t.startswith(str(b)) for t in links.values())
    assert "data_syn/000000-color.png" not in links and "cameras" not in links
    assert result.frames_file.read_text() == "0000/000003\n0001/000001\n"


def test_a_regular_file_of_out_is_not_overwritten(two_roots, tmp_path: Path):
    a, b = two_roots
    out = tmp_path / "out"
    (out / "data" / "0000").mkdir(parents=True)
    own = out / "data" / "0000" / "000003-meta.mat"
    own.write_text("mine")
    with pytest.raises(YCBFormatError, match="refusing to overwrite") as info:
        merge_roots([a, b], out)
    assert str(own) in str(info.value)
    assert own.read_text() == "mine" and not own.is_symlink()
    assert not (out / "data" / "0000" / "000001-color.png").exists()  # nothing written


def test_lists_of_a_root_that_was_not_merged_are_not_overwritten(two_roots, tmp_path: Path):
    out = tmp_path / "out"
    (out / "image_sets").mkdir(parents=True)
    (out / "image_sets" / "real.txt").write_text("0048/000001\n")
    with pytest.raises(YCBFormatError, match="real.txt"):
        merge_roots(two_roots, out)
    assert (out / "image_sets" / "real.txt").read_text() == "0048/000001\n"


def test_a_folder_of_out_that_is_a_link_is_not_written_through(two_roots, tmp_path: Path):
    out, elsewhere = tmp_path / "out", tmp_path / "elsewhere"
    elsewhere.mkdir()
    out.mkdir()
    (out / "data").symlink_to(elsewhere)
    with pytest.raises(YCBFormatError, match="is a link"):
        merge_roots(two_roots, out)
    assert not list(elsewhere.iterdir())


# ------------------------------------------------------------------ ycb-tools merge


def test_cli_merges_and_says_what(two_roots, tmp_path: Path, capsys):
    a, b = two_roots
    out = tmp_path / "out"
    assert main(["merge", str(a), str(b), "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"merged 4 frames (3 real) of 2 roots into {out}"
    assert (out / "image_sets" / "real.txt").is_file()


def test_cli_missing_root_exits_2_with_one_line(two_roots, tmp_path: Path, capsys):
    argv = ["merge", str(two_roots[0]), str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")]
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1 and "Traceback" not in captured.err
    assert captured.err.startswith("ycb-tools merge: error: ")
    assert "nowhere: dataset root is not a folder" in captured.err
    assert captured.out == "" and not (tmp_path / "o").exists()


def test_cli_conflict_exits_2(two_roots, tmp_path: Path, capsys):
    a, b = two_roots
    (b / "data/0000/000001-color.png").write_text("other bytes")
    assert main(["merge", str(a), str(b), "--out", str(tmp_path / "o")]) == 2
    assert "differs from" in capsys.readouterr().err


def test_cli_unwritable_out(two_roots, tmp_path: Path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["merge", *map(str, two_roots), "--out", str(blocker / "out")]) == 2
    assert "--out" in capsys.readouterr().err


def test_cli_needs_a_root(tmp_path: Path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["merge", "--out", str(tmp_path / "o")])
    assert info.value.code == 2


# ------------------------------------------------------------------ the real development frames


def test_real_development_root(shared_data: Path, tmp_path: Path):
    dev, mini = shared_data / "ycbv_real_dev", shared_data / "ycbv_mini"
    if not (dev.is_dir() and mini.is_dir()):
        pytest.skip(f"real development frames not found at {dev} and {mini} (YCB_SHARED_DATA)")
    start = time.perf_counter()
    result = merge_roots([dev, mini], tmp_path / "real_dev")
    out = result.out
    real = read_list(out / "image_sets" / "real.txt")
    assert len(real) == 31 and len(result.frames) == 32  # and mini's synthetic frame
    assert {n.split("/")[1] for n in real} == {"0000", "0001", "0002"}
    dataset = YCBVideo(out)
    frame = dataset.frame("0002/000001")
    assert frame.class_ids == (5, 7, 9, 10, 16, 18)
    for pose in frame.poses.values():
        assert pose.shape == (3, 4)
        np.testing.assert_allclose(pose[:, :3].T @ pose[:, :3], np.eye(3), atol=1e-3)
    mug = dataset.model_points(14)
    assert dataset.class_names[13] == "025_mug" and mug.shape[1] == 3 and len(mug) > 1000
    assert time.perf_counter() - start < 5.0


SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "real_dev_root.sh"


def _script(cwd: Path, *args: str, **env: str) -> subprocess.CompletedProcess:
    """``bash scripts/real_dev_root.sh ARGS`` run in ``cwd``."""
    venv = Path(sys.executable).parent.parent  # the venv running the tests holds ycb-tools
    if not (venv / "bin" / "ycb-tools").exists():
        pytest.skip(f"{venv}/bin/ycb-tools is not installed")
    environ = {**os.environ, "VENV": str(venv), **env}
    return subprocess.run(
        ["bash", str(SCRIPT), *args],
        capture_output=True, text=True, env=environ, cwd=cwd, timeout=120,
    )  # fmt: skip


def test_real_dev_root_script_prints_the_root(shared_data: Path, tmp_path: Path):
    if not (shared_data / "ycbv_real_dev").is_dir():
        pytest.skip(f"real development frames not found at {shared_data / 'ycbv_real_dev'}")
    result = _script(tmp_path, "real_dev", YCB_SHARED_DATA=str(shared_data.absolute()))
    assert result.returncode == 0, result.stderr
    root = tmp_path / "real_dev"  # relative to the caller's folder, printed absolute
    assert result.stdout == f"{root}\n"
    assert len(read_list(root / "image_sets" / "real.txt")) == 31
    assert "merged 32 frames (31 real) of 2 roots" in result.stderr


def test_real_dev_root_script_fails_without_the_shared_data(tmp_path: Path):
    result = _script(tmp_path, "out", YCB_SHARED_DATA="nowhere")
    assert result.returncode == 1 and result.stdout == ""
    assert "no YCB-Video frames at" in result.stderr and "YCB_SHARED_DATA" in result.stderr
    assert not (tmp_path / "out").exists()
