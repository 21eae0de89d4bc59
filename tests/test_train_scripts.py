"""scripts/train_symnet_shapes.sh, scripts/eval_symnet_shapes.sh and
scripts/tune_pose_black.sh refuse what they do not know before any work, exit 2 and say what
they take."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"

CASES = {
    "unknown variant": (
        ["train_symnet_shapes.sh", "colour"],
        "usage:.*norgb\\|stage3\\|finetune",
    ),
    "no checkpoint": (["eval_symnet_shapes.sh"], "usage:.*RUN_OR_CHECKPOINT NAME"),
    "an argument": (["tune_pose_black.sh", "joint"], "usage:.*no arguments"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_arguments_exit_2_with_the_usage(case: str, tmp_path: Path):
    argv, message = CASES[case]
    env = {"PATH": "/usr/bin:/bin", "CACHE": str(tmp_path), "HOME": str(tmp_path)}
    done = subprocess.run(
        ["bash", str(SCRIPTS / argv[0]), *argv[1:]], capture_output=True, text=True, env=env
    )
    assert done.returncode == 2, (done.returncode, done.stderr)
    assert re.search(message, done.stderr), done.stderr
    assert not any(tmp_path.iterdir()), "nothing is written before the arguments are checked"
