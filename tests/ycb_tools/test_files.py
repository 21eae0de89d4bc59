"""ycb_tools.files: atomic writes and the removal of a killed write's temporaries."""

from __future__ import annotations

import errno
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ycb_tools import files
from ycb_tools.files import remove_stale_temporaries, write_bytes_atomic


def test_write_bytes_atomic_writes_the_content(tmp_path: Path):
    target = tmp_path / "out.bin"
    write_bytes_atomic(target, b"\x00payload\xff")
    assert target.read_bytes() == b"\x00payload\xff"


def test_write_bytes_atomic_replaces_an_old_file(tmp_path: Path):
    target = tmp_path / "out.bin"
    target.write_bytes(b"old content, longer than the new one")
    write_bytes_atomic(target, b"new")
    assert target.read_bytes() == b"new"


def test_write_bytes_atomic_accepts_a_string_path(tmp_path: Path):
    write_bytes_atomic(str(tmp_path / "out.bin"), b"x")
    assert (tmp_path / "out.bin").read_bytes() == b"x"


def test_written_file_is_rw_r_r_whatever_the_umask(tmp_path: Path):
    old = os.umask(0o077)  # mkstemp alone would give 0o600
    try:
        write_bytes_atomic(tmp_path / "out.bin", b"x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "out.bin").stat().st_mode) == 0o644


def test_write_bytes_atomic_leaves_only_the_target(tmp_path: Path):
    write_bytes_atomic(tmp_path / "out.bin", b"x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bin"]


def test_missing_folder_error_names_the_target(tmp_path: Path):
    target = tmp_path / "nowhere" / "out.bin"
    with pytest.raises(FileNotFoundError) as info:
        write_bytes_atomic(target, b"x")
    assert info.value.errno == errno.ENOENT
    assert info.value.filename == str(target)
    assert ".tmp" not in str(info.value)


@pytest.mark.parametrize("how", ["parent is a file", "path is a folder"])
def test_unwritable_target_is_named_and_no_temporary_is_left(tmp_path: Path, how: str):
    if how == "parent is a file":
        (tmp_path / "blocker").write_text("x")
        target = tmp_path / "blocker" / "out.json"
    else:
        target = tmp_path / "out.json"
        target.mkdir()
    before = sorted(os.listdir(tmp_path))
    with pytest.raises(OSError) as info:
        write_bytes_atomic(target, b"{}")
    assert str(target) in str(info.value) and ".tmp" not in str(info.value)
    assert sorted(os.listdir(tmp_path)) == before
    if target.is_dir():
        assert os.listdir(target) == []


def test_failed_rename_removes_the_temporary(tmp_path: Path, monkeypatch):
    def refuse(src, dst):
        raise PermissionError(errno.EACCES, "Permission denied", src)

    monkeypatch.setattr(files.os, "replace", refuse)
    target = tmp_path / "out.bin"
    with pytest.raises(PermissionError) as info:
        write_bytes_atomic(target, b"x")
    assert info.value.filename == str(target)
    assert list(tmp_path.iterdir()) == []


def test_interrupted_write_removes_the_temporary(tmp_path: Path, monkeypatch):
    def interrupt(fd):
        raise KeyboardInterrupt

    monkeypatch.setattr(files.os, "fsync", interrupt)
    with pytest.raises(KeyboardInterrupt):
        write_bytes_atomic(tmp_path / "out.bin", b"x")
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ stale temporaries


@pytest.fixture
def killed_write(tmp_path: Path) -> dict[str, Path]:
    """``last.pt`` written whole, beside its own stale temporary and another file's."""
    target = tmp_path / "last.pt"
    write_bytes_atomic(target, b"whole")
    left = tmp_path / ".last.pt.abc123.tmp"  # what a SIGKILL during a write leaves
    left.write_bytes(b"half")
    other = tmp_path / ".best.pt.abc123.tmp"
    other.write_bytes(b"half")
    return {"target": target, "left": left, "other": other}


def test_stale_temporaries_of_a_killed_write_are_removed(killed_write: dict[str, Path]):
    assert remove_stale_temporaries(killed_write["target"]) == [killed_write["left"]]
    assert not killed_write["left"].exists()


def test_other_files_temporaries_and_the_target_stay(killed_write: dict[str, Path]):
    remove_stale_temporaries(killed_write["target"])
    folder = killed_write["target"].parent
    assert sorted(p.name for p in folder.iterdir()) == [".best.pt.abc123.tmp", "last.pt"]
    assert killed_write["target"].read_bytes() == b"whole"


def test_no_stale_temporaries_removes_nothing(tmp_path: Path):
    (tmp_path / "last.pt").write_bytes(b"whole")
    assert remove_stale_temporaries(tmp_path / "last.pt") == []
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"]


def test_a_kill_during_an_atomic_write_leaves_the_old_file_whole(tmp_path: Path):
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
