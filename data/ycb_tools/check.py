"""Check a YCB-Video root (or a list of its frames) in one pass, collecting every problem."""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from ycb_tools.errors import YCBFormatError
from ycb_tools.reader import (
    YCBVideo,
    frame_exists,
    load_frame,
    normalize_frame_name,
    read_points_xyz,
)

logger = logging.getLogger(__name__)


@dataclass
class CheckReport:
    """What :func:`check_dataset` found.

    Attributes:
        frames: frames examined.
        good_frames: frames without problems.
        instances: class id -> object instances (poses) in the good frames.
        problems: one ``"FILE: problem"`` string each.
    """

    frames: int = 0
    good_frames: int = 0
    instances: Counter = field(default_factory=Counter)
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def check_dataset(
    root: str | Path, names: Iterable[str] | None = None, list_file: str | Path | None = None
) -> CheckReport:
    """Read every frame of ``names`` (default: all frames found under the root) and the model
    points of every class seen; never stops at the first problem.

    Args:
        root: the dataset root.
        names: frame names; ``list_file`` is only used to word "listed but missing" problems.
    """
    dataset = YCBVideo(root)
    report = CheckReport()
    try:
        class_names = dataset.class_names
    except YCBFormatError as e:
        report.problems.append(str(e))
        return report
    names = list(dataset.frame_names() if names is None else names)
    if not names:
        report.problems.append(f"{dataset.root}: no frames found under data/ or data_syn/")
    source = f" (listed in {list_file})" if list_file else ""
    for name in names:
        report.frames += 1
        if not frame_exists(dataset.root, name):
            path = dataset.root / normalize_frame_name(name)
            report.problems.append(f"{path}: frame{source} does not exist")
            continue
        frame, problems = load_frame(dataset.root, name, class_names)
        if frame is None:
            report.problems.extend(problems)
            continue
        report.good_frames += 1
        report.instances.update(frame.class_ids)
        logger.debug("checked %s", name)
    for class_id in sorted(report.instances):
        path = dataset.root / "models" / class_names[class_id - 1] / "points.xyz"
        try:
            read_points_xyz(path)
        except YCBFormatError as e:
            report.problems.append(str(e))
    return report
