"""The can-it-learn test of orientation (scripts/can_it_learn.py): the estimator (default
network: model-coordinate outputs on a centred cloud, no symmetry features) trained on 12
rendered frames of four objects whose shape fixes their rotation must bring the median rotation
error on those frames under 10 degrees in 80 epochs (under 2 CPU minutes), and its ADD-S AUC
must stand well above the random-rotation control.

Measured (this 2-core CPU): 7.2 degrees, every instance within 45, ADD-S AUC 92.4 against 75.9
for the control, 103 s. DenseFusion's per-point poses (``--output pose --no-centre``) stay at
45-74 degrees in 40 epochs and reach 11 only at 120.
"""

from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def result(tmp_path_factory, load_script) -> dict:
    render = pytest.importorskip("ycb_tools.render")
    try:
        render.Renderer(16, 16).release()
    except render.RendererUnavailable as e:
        pytest.skip(str(e))
    out = tmp_path_factory.mktemp("can_it_learn")
    return load_script("can_it_learn").can_it_learn(out, frames=12, epochs=80)


def test_training_runs_and_lowers_the_distance(result):
    assert result["samples"] >= 24
    assert result["last_distance"] < result["first_distance"]


def test_rotation_is_learnt_on_the_training_frames(result):
    assert result["rotation_median_deg"] < 10.0
    assert result["add_s_auc"] > result["control_add_s_auc"] + 10
