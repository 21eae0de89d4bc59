"""ycb_tools.check: check_dataset reads every frame and model, reporting every problem."""

from __future__ import annotations

from pathlib import Path

import pytest

from ycb_tools.check import CheckReport, check_dataset
from ycb_tools.reader import read_list


@pytest.fixture(scope="module")
def clean(written_root: Path) -> CheckReport:
    return check_dataset(written_root)


@pytest.fixture(scope="module")
def broken(broken_root: Path, broken_list: Path) -> CheckReport:
    return check_dataset(broken_root, read_list(broken_list), list_file=broken_list)


def test_clean_root_has_no_problems(clean: CheckReport):
    assert clean.ok and clean.problems == []


def test_clean_root_counts_its_frames(clean: CheckReport):
    assert (clean.frames, clean.good_frames) == (3, 3)


def test_clean_root_counts_the_instances_per_class(clean: CheckReport):
    # 000001 and 000002: 8, 14, 21; data_syn/000000: 20, 6, 2, 16, 8, 4
    assert dict(clean.instances) == {8: 3, 14: 2, 21: 2, 20: 1, 6: 1, 2: 1, 16: 1, 4: 1}


def test_every_problem_is_reported(broken: CheckReport):
    assert not broken.ok
    assert len(broken.problems) == 5, broken.problems


@pytest.mark.parametrize(
    "expected",
    [
        ("000001-color.png: file is missing",),
        ("000001-depth.png: truncated PNG",),
        ("000000-label.png: not a PNG file",),
        ("000099: frame (listed in", "does not exist"),
        ("009_gelatin_box/points.xyz",),
    ],
    ids=["missing colour", "truncated depth", "label not a PNG", "listed missing", "points"],
)
def test_each_problem_is_named(broken: CheckReport, expected: tuple[str, ...]):
    assert any(all(e in p for e in expected) for p in broken.problems), broken.problems


def test_listed_missing_frame_names_the_list_file(broken: CheckReport, broken_list: Path):
    (line,) = [p for p in broken.problems if "000099" in p]
    assert line.endswith(f"0000/000099: frame (listed in {broken_list}) does not exist")


def test_only_frames_without_problems_count(broken: CheckReport):
    assert (broken.frames, broken.good_frames) == (4, 1)
    assert dict(broken.instances) == {8: 1, 14: 1, 21: 1}  # those of 000002


def test_names_restrict_the_check(broken_root: Path):
    report = check_dataset(broken_root, ["0000/000002"])
    assert (report.frames, report.good_frames) == (1, 1)
    assert len(report.problems) == 1 and "009_gelatin_box/points.xyz" in report.problems[0]


def test_missing_frame_without_list_file(written_root: Path):
    report = check_dataset(written_root, ["data/0000/000099"])
    assert report.problems == [f"{written_root}/data/0000/000099: frame does not exist"]


def test_missing_short_named_frame_names_its_path(written_root: Path):
    report = check_dataset(written_root, ["0000/000099"])
    assert report.problems == [f"{written_root}/data/0000/000099: frame does not exist"]


def test_root_without_frames(tmp_path: Path):
    report = check_dataset(tmp_path)
    assert report.frames == 0
    assert report.problems == [f"{tmp_path}: no frames found under data/ or data_syn/"]


def test_unreadable_class_names_stop_the_check(tmp_path: Path):
    (tmp_path / "image_sets").mkdir()
    (tmp_path / "image_sets" / "classes.txt").write_text("\n")
    report = check_dataset(tmp_path)
    assert report.problems == [f"{tmp_path}/image_sets/classes.txt: no class names"]
