"""ycb_tools.errors: YCBFormatError names the file and the problem."""

from __future__ import annotations

from pathlib import Path

import pytest

from ycb_tools import YCBFormatError


def test_message_is_path_colon_problem():
    error = YCBFormatError(Path("root/data/0000/000001-depth.png"), "truncated PNG")
    assert str(error) == "root/data/0000/000001-depth.png: truncated PNG"


def test_path_and_problem_are_kept():
    error = YCBFormatError(Path("a/b.mat"), "no 'poses'")
    assert (error.path, error.problem) == ("a/b.mat", "no 'poses'")


def test_is_a_value_error():
    with pytest.raises(ValueError, match="^x: bad$"):
        raise YCBFormatError("x", "bad")
