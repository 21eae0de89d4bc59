"""scripts/train_symnet_shapes.sh, scripts/eval_symnet_shapes.sh and
scripts/tune_pose_black.sh refuse what they do not know before any work, exit 2 and say what
they take; scripts/symnet_base.sh finds the 21-object SymmetryNet the shipped one is
fine-tuned from."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from symmetrynet.engine.checkpoint import load_checkpoint
from symmetrynet.predictor import CHECKPOINT_KIND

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


def _base(tmp_path: Path, runs: Path) -> subprocess.CompletedProcess:
    env = {"PATH": "/usr/bin:/bin", "CACHE": str(tmp_path / "cache"), "RUNS": str(runs)}
    return subprocess.run(
        ["bash", str(SCRIPTS / "symnet_base.sh")], capture_output=True, text=True, env=env
    )


def test_symnet_base_prefers_the_base_run(tmp_path: Path):
    run = tmp_path / "runs" / "symnet_all"
    run.mkdir(parents=True)
    (run / "last.pt").write_bytes(b"x")
    done = _base(tmp_path, tmp_path / "runs")
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == str(run / "last.pt")
    assert not (tmp_path / "cache").exists()


def test_symnet_base_from_git_history(tmp_path: Path):
    """Without the run: the weights shipped before the fine-tune, from commit 195341a, a
    SymmetryNet checkpoint that loads with weights_only."""
    root = SCRIPTS.parent
    blob = "195341a:symmetrynet/weights/symmetrynet_ycb.pt"
    has = subprocess.run(["git", "-C", str(root), "cat-file", "-e", blob], capture_output=True)
    if has.returncode != 0:
        pytest.skip("no git history holding commit 195341a (a shallow clone or no clone)")
    done = _base(tmp_path, tmp_path / "runs")
    assert done.returncode == 0, done.stderr
    out = Path(done.stdout.strip())
    assert out == tmp_path / "cache" / "symnet_ycb21.pt"
    data = load_checkpoint(out, CHECKPOINT_KIND)
    assert data["model"]
    assert [p.name for p in out.parent.iterdir()] == ["symnet_ycb21.pt"]  # no temporary left
    again = _base(tmp_path, tmp_path / "runs")
    assert again.returncode == 0 and again.stdout.strip() == str(out)
