"""write_frame round-trips exactly; `ycb-tools check` reports every problem in one pass."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from ycb_tools import YCBFormatError
from ycb_tools.cli import main
from ycb_tools.reader import YCBVideo
from ycb_tools.writer import write_frame

NAMES = ["data/0000/000001", "data/0000/000002", "data_syn/000000"]


def _assert_same(a, b):
    assert a.name == b.name
    for key in ("rgb", "depth", "label", "K"):
        x, y = getattr(a, key), getattr(b, key)
        assert x.dtype == y.dtype and x.shape == y.shape, key
        np.testing.assert_array_equal(x, y, err_msg=key)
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


@pytest.fixture(scope="module")
def written_root(ycb_sample_root: Path, tmp_path_factory) -> Path:
    """The sample frames read and written again by the project's writer."""
    root = tmp_path_factory.mktemp("written")
    source = YCBVideo(ycb_sample_root)
    for name in NAMES:
        write_frame(root, source.frame(name))
    shutil.copytree(ycb_sample_root / "models", root / "models")
    return root


def test_write_then_read_is_identical(ycb_sample_root: Path, written_root: Path):
    source, copy = YCBVideo(ycb_sample_root), YCBVideo(written_root)
    for name in NAMES:
        _assert_same(source.frame(name), copy.frame(name))
    leftovers = [p for p in written_root.rglob("*") if p.name.startswith(".")]
    assert leftovers == []  # no temporary files


def test_writer_refuses_bad_frames(ycb_sample_root: Path, tmp_path: Path):
    frame = YCBVideo(ycb_sample_root).frame(NAMES[0])
    frame.depth = frame.depth.copy()
    frame.depth[0, 0] = 7.0  # 70000 > 65535 at factor 10000
    with pytest.raises(YCBFormatError, match="does not fit 16 bits"):
        write_frame(tmp_path, frame)
    assert not any(tmp_path.rglob("*-meta.mat"))
    frame = YCBVideo(ycb_sample_root).frame(NAMES[0])
    frame.poses[30] = frame.poses[8]
    with pytest.raises(YCBFormatError, match=r"class ids \[30\]"):
        write_frame(tmp_path, frame)


def test_check_clean_root(written_root: Path, capsys):
    assert main(["check", str(written_root)]) == 0
    out = capsys.readouterr().out
    assert "frames: 3 (3 without problems)" in out
    assert "009_gelatin_box" in out and "problems: 0" in out


def test_check_reports_every_problem(written_root: Path, tmp_path: Path, capsys):
    root = tmp_path / "broken"
    shutil.copytree(written_root, root)
    (root / "data" / "0000" / "000001-depth.png").write_bytes(b"\x89PNG\r\n\x1a\nxx")
    (root / "data" / "0000" / "000001-color.png").unlink()
    (root / "data_syn" / "000000-label.png").write_bytes(b"junk")
    (root / "models" / "009_gelatin_box" / "points.xyz").write_text("oops\n")
    listing = tmp_path / "list.txt"
    listing.write_text("0000/000001\n0000/000002\ndata_syn/000000\n0000/000099\n")
    assert main(["check", str(root), "--list", str(listing)]) == 1
    out = capsys.readouterr().out
    problems = [line for line in out.splitlines() if line.startswith("problem:")]
    assert len(problems) == 5, out
    assert any("000001-color.png: file is missing" in p for p in problems)
    assert any("000001-depth.png: truncated PNG" in p for p in problems)
    assert any("000000-label.png: not a PNG file" in p for p in problems)
    assert any("000099: frame (listed in" in p and "does not exist" in p for p in problems)
    assert any("009_gelatin_box/points.xyz" in p for p in problems)
    assert "frames: 4 (1 without problems)" in out and "problems: 5" in out


def test_check_bad_arguments(tmp_path: Path, capsys):
    assert main(["check", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err
    assert "error:" in err and "not a folder" in err and "Traceback" not in err
    assert main(["check", str(tmp_path), "--list", str(tmp_path / "none.txt")]) == 2
    assert "cannot read list file" in capsys.readouterr().err
    assert main(["check", str(tmp_path)]) == 1
    assert "no frames found" in capsys.readouterr().out


def test_stale_temporaries_of_a_killed_write_are_removed(tmp_path: Path):
    from ycb_tools.files import remove_stale_temporaries, write_bytes_atomic

    target = tmp_path / "last.pt"
    write_bytes_atomic(target, b"whole")
    left = tmp_path / ".last.pt.abc123.tmp"  # what a SIGKILL during a write leaves
    left.write_bytes(b"half")
    other = tmp_path / ".best.pt.abc123.tmp"
    other.write_bytes(b"half")
    assert remove_stale_temporaries(target) == [left]
    assert sorted(p.name for p in tmp_path.iterdir()) == [".best.pt.abc123.tmp", "last.pt"]
    assert target.read_bytes() == b"whole"


def test_a_kill_during_an_atomic_write_leaves_the_old_file_whole(tmp_path: Path):
    import os
    import signal
    import subprocess
    import sys
    import time

    target = tmp_path / "last.pt"
    target.write_bytes(b"old")
    # a child that stops inside write_bytes_atomic, after writing, before fsync and rename
    code = (
        "import os, sys, time\n"
        "from ycb_tools import files\n"
        "def stall(fd):\n"
        "    print('writing', flush=True); time.sleep(60)\n"
        "files.os.fsync = stall\n"
        f"files.write_bytes_atomic({str(target)!r}, b'new' * 1000000)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2] / "data")}
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, env=env)
    assert child.stdout.readline().strip() == b"writing"
    time.sleep(0.1)
    child.send_signal(signal.SIGKILL)
    assert child.wait(timeout=30) == -signal.SIGKILL
    assert target.read_bytes() == b"old"
    (tmp,) = tmp_path.glob(".last.pt.*.tmp")
    assert tmp.stat().st_size == 3_000_000
