"""ycb_tools.clikit: one-line errors, read_rgbd, the output checks and run."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from ycb_tools import YCBFormatError, clikit
from ycb_tools.clikit import (
    add_rgbd_arguments,
    check_output_file,
    check_output_folder,
    new_parser,
    read_rgbd,
    run,
)


@pytest.fixture
def read_only(monkeypatch) -> set[Path]:
    """Folders to treat as not writable (``os.access`` says so; root writes anywhere)."""
    folders: set[Path] = set()
    real = os.access

    def access(path, mode, **kwargs):
        if Path(path) in folders and mode & os.W_OK:
            return False
        return real(path, mode, **kwargs)

    monkeypatch.setattr(clikit.os, "access", access)
    return folders


# ------------------------------------------------------------------ check_output_file


def test_output_file_not_given_passes():
    assert check_output_file(None, "--out") is None


def test_output_file_in_a_writable_folder_passes(tmp_path: Path):
    assert check_output_file(tmp_path / "out.json", "--out") is None
    assert list(tmp_path.iterdir()) == []  # nothing is created


def test_output_file_that_is_a_folder(tmp_path: Path):
    with pytest.raises(ValueError) as info:
        check_output_file(tmp_path, "--out")
    assert str(info.value) == f"--out {tmp_path}: cannot write the file (it is a folder)"


def test_output_file_in_a_missing_folder(tmp_path: Path):
    path = tmp_path / "none" / "out.json"
    with pytest.raises(ValueError) as info:
        check_output_file(path, "--viz")
    expected = f"--viz {path}: cannot write the file (folder {tmp_path / 'none'} does not exist)"
    assert str(info.value) == expected


def test_output_file_under_a_file(tmp_path: Path):
    (tmp_path / "blocker").write_text("x")
    path = tmp_path / "blocker" / "out.json"
    with pytest.raises(ValueError) as info:
        check_output_file(path, "--out")
    expected = f"--out {path}: cannot write the file ({tmp_path / 'blocker'} is not a folder)"
    assert str(info.value) == expected


def test_output_file_in_a_read_only_folder(tmp_path: Path, read_only: set[Path]):
    read_only.add(tmp_path)
    with pytest.raises(ValueError) as info:
        check_output_file(tmp_path / "out.json", "--out")
    expected = f"--out {tmp_path / 'out.json'}: cannot write the file (folder {tmp_path} is "
    assert str(info.value) == expected + "not writable)"


# ------------------------------------------------------------------ check_output_folder


def test_existing_writable_output_folder_passes(tmp_path: Path):
    assert check_output_folder(tmp_path, "--out") is None


def test_new_output_folder_passes_and_is_not_created(tmp_path: Path):
    assert check_output_folder(tmp_path / "a" / "b", "--out") is None
    assert list(tmp_path.iterdir()) == []


def test_output_folder_that_is_a_file(tmp_path: Path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError) as info:
        check_output_folder(tmp_path / "file", "--out")
    expected = f"--out {tmp_path / 'file'}: cannot create the folder (it is a file, so not "
    assert str(info.value) == expected + "writable)"


def test_output_folder_under_a_file(tmp_path: Path):
    (tmp_path / "file").write_text("x")
    path = tmp_path / "file" / "a" / "ds"
    with pytest.raises(ValueError) as info:
        check_output_folder(path, "--out")
    expected = f"--out {path}: cannot create the folder ({tmp_path / 'file'} is a file, so not "
    assert str(info.value) == expected + "writable)"


def test_output_folder_under_a_read_only_folder(tmp_path: Path, read_only: set[Path]):
    read_only.add(tmp_path)
    path = tmp_path / "new" / "ds"
    with pytest.raises(ValueError) as info:
        check_output_folder(path, "--out")
    assert str(info.value) == f"--out {path}: cannot create the folder ({tmp_path} is not writable)"


# ------------------------------------------------------------------ parser and run


def _parser(command):
    """A ``tool`` parser whose one subcommand ``go`` calls ``command(args)``."""
    parser, sub = new_parser("tool", "a test tool")
    go = sub.add_parser("go")
    go.add_argument("--n", type=int, default=0)
    go.set_defaults(run=command)
    return parser


def test_run_returns_the_commands_status():
    assert run(_parser(lambda args: 7 + args.n), ["go", "--n", "3"]) == 10


def test_new_parser_has_verbose():
    args = _parser(lambda args: 0).parse_args(["-v", "go"])
    assert args.verbose is True and args.command == "go"


def test_user_error_is_one_line_and_status_2(capsys):
    def fail(args):
        raise ValueError("first line\n\n  second line  \n")

    assert run(_parser(fail), ["go"]) == 2
    captured = capsys.readouterr()
    assert captured.err == "tool go: error: first line; second line\n"
    assert captured.out == ""


def test_format_error_is_a_user_error_when_listed(capsys):
    def fail(args):
        raise YCBFormatError("a/b.png", "truncated PNG")

    assert run(_parser(fail), ["go"], (YCBFormatError,)) == 2
    assert capsys.readouterr().err == "tool go: error: a/b.png: truncated PNG\n"


def test_os_error_is_a_user_error_by_default(capsys):
    def fail(args):
        raise FileNotFoundError(2, "No such file or directory", "x.json")

    assert run(_parser(fail), ["go"]) == 2
    err = capsys.readouterr().err
    assert err == "tool go: error: [Errno 2] No such file or directory: 'x.json'\n"


def test_other_errors_are_not_caught():
    def fail(args):
        raise RuntimeError("a bug")

    with pytest.raises(RuntimeError, match="a bug"):
        run(_parser(fail), ["go"])


def test_usage_error_is_one_line_and_status_2(capsys):
    with pytest.raises(SystemExit) as info:
        run(_parser(lambda args: 0), ["go", "--n", "many"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("tool go: error: argument --n: invalid int value: 'many'")
    assert err.endswith(" (see tool go --help)\n") and err.count("\n") == 1


def test_subcommand_is_required(capsys):
    with pytest.raises(SystemExit) as info:
        _parser(lambda args: 0).parse_args([])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err == "tool: error: the following arguments are required: command (see tool --help)\n"


# ------------------------------------------------------------------ read_rgbd


@pytest.fixture
def rgbd_files(tmp_path: Path) -> argparse.Namespace:
    """A 4x6 RGB-D image on disk: red-ish colour, depth 1500 mm, K from fx, fy, cx, cy."""
    rgb = np.zeros((4, 6, 3), np.uint8)
    rgb[..., 0], rgb[..., 1], rgb[..., 2] = 200, 100, 50
    cv2.imwrite(str(tmp_path / "rgb.png"), rgb[..., ::-1])
    cv2.imwrite(str(tmp_path / "depth.png"), np.full((4, 6), 1500, np.uint16))
    (tmp_path / "K.json").write_text(json.dumps({"fx": 500, "fy": 400, "cx": 3, "cy": 2}))
    parser = argparse.ArgumentParser()
    add_rgbd_arguments(parser)
    flags = ["--rgb", "rgb.png", "--depth", "depth.png", "--intrinsics", "K.json"]
    args = parser.parse_args(flags)
    for name in ("rgb", "depth", "intrinsics"):
        setattr(args, name, tmp_path / getattr(args, name))
    return args


def test_rgbd_depth_scale_defaults_to_millimetres(rgbd_files: argparse.Namespace):
    assert rgbd_files.depth_scale == 1000.0


def test_read_rgbd_colour_is_rgb(rgbd_files: argparse.Namespace):
    rgb, _, _ = read_rgbd(rgbd_files)
    assert rgb.shape == (4, 6, 3) and rgb.dtype == np.uint8
    assert rgb[0, 0].tolist() == [200, 100, 50]


def test_read_rgbd_depth_is_metres(rgbd_files: argparse.Namespace):
    _, depth, _ = read_rgbd(rgbd_files)
    assert depth.dtype == np.float32
    np.testing.assert_array_equal(depth, np.full((4, 6), 1.5, np.float32))


def test_read_rgbd_depth_scale_divides(rgbd_files: argparse.Namespace):
    rgbd_files.depth_scale = 10000.0
    _, depth, _ = read_rgbd(rgbd_files)
    np.testing.assert_allclose(depth, 0.15)


def test_read_rgbd_intrinsics(rgbd_files: argparse.Namespace):
    _, _, K = read_rgbd(rgbd_files)
    np.testing.assert_array_equal(K, [[500.0, 0.0, 3.0], [0.0, 400.0, 2.0], [0.0, 0.0, 1.0]])


def test_read_rgbd_names_the_missing_file(rgbd_files: argparse.Namespace):
    rgbd_files.depth.unlink()
    with pytest.raises(YCBFormatError) as info:
        read_rgbd(rgbd_files)
    assert info.value.path == str(rgbd_files.depth)
    assert info.value.problem == "file is missing"
