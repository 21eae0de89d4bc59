"""The can-it-learn test of orientation (scripts/can_it_learn.py): plain DenseFusion trained on
12 rendered frames of four objects whose shape fixes their rotation must bring the median
rotation error on those frames under 10 degrees in 40 epochs (about 1.5 CPU minutes).

It fails today (measured: 73.7 degrees, 43 % within 45; the training distance falls from
about 14 to 8 cm): the pose network learns rotation far too slowly. It is marked as an
expected failure, strictly, so that the change that fixes rotation turns it into a plain test.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "can_it_learn.py"


@pytest.fixture(scope="module")
def result(tmp_path_factory) -> dict:
    render = pytest.importorskip("ycb_tools.render")
    try:
        render.Renderer(16, 16).release()
    except render.RendererUnavailable as e:
        pytest.skip(str(e))
    spec = importlib.util.spec_from_file_location("can_it_learn", SCRIPT)
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.can_it_learn(tmp_path_factory.mktemp("can_it_learn"), frames=12, epochs=40)


def test_training_runs_and_lowers_the_distance(result):
    """(A plain test: should the run itself fail, this fails, not the expected failure.)"""
    assert result["samples"] >= 24
    assert result["last_distance"] < result["first_distance"]


@pytest.mark.xfail(
    strict=True, reason="issue 23: the pose network does not learn rotation yet (73.7 deg)"
)
def test_rotation_is_learnt_on_the_training_frames(result):
    assert result["rotation_median_deg"] < 10.0
    assert result["add_s_auc"] > result["control_add_s_auc"] + 10
