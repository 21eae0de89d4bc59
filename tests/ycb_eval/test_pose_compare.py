"""ycb_eval.pose_compare: the paired AUC difference and its bootstrap interval."""

from __future__ import annotations

import numpy as np
import pytest

from ycb_eval.pose_compare import _aucs, paired_auc_gap
from ycb_eval.pose_metrics import auc


def test_closed_form_matches_the_toolbox_auc():
    rng = np.random.default_rng(3)
    for n in (1, 2, 7, 40):
        d = rng.uniform(0.0, 0.15, size=n)
        d[rng.random(n) < 0.2] = np.inf
        d[rng.random(n) < 0.1] = np.nan
        assert _aucs(d, 0.1) == pytest.approx(auc(d), abs=1e-9)
    assert _aucs(np.array([0.2, np.inf]), 0.1) == 0.0


def test_gap_of_one_run_is_the_auc_difference_and_its_interval_holds_it():
    rng = np.random.default_rng(0)
    b = rng.uniform(0.0, 0.05, size=60)
    a = b * 0.5  # a is better on every instance
    gap = paired_auc_gap(a, b, resamples=400)
    assert gap.mean == pytest.approx(auc(a) - auc(b))
    assert gap.instances == 60 and len(gap.runs) == 1
    assert 0 < gap.low <= gap.mean <= gap.high
    # the same estimator against itself: no difference at all
    same = paired_auc_gap(b, b, resamples=50)
    assert (same.mean, same.low, same.high) == (0.0, 0.0, 0.0)


def test_runs_average_and_a_difference_that_flips_with_the_run_is_not_significant():
    rng = np.random.default_rng(1)
    base = rng.uniform(0.012, 0.04, size=(4, 30))
    # a is 1 cm worse in runs 0 and 1, 1 cm better in runs 2 and 3
    shift = np.array([0.01, 0.01, -0.01, -0.01])[:, None]
    gap = paired_auc_gap(base + shift, base, resamples=300)
    each = [auc(base[k] + shift[k]) - auc(base[k]) for k in range(4)]
    assert gap.runs == pytest.approx(each)
    assert gap.mean == pytest.approx(np.mean(each))
    assert gap.spread[0] < -5 and gap.spread[1] > 5
    assert gap.low < 0 < gap.high
    # one run alone is far outside zero
    assert paired_auc_gap(base[0] + 0.01, base[0], resamples=300).high < 0


def test_missed_instances_count_as_failures():
    a = np.array([0.01, np.inf, 0.01, 0.01])
    b = np.full(4, 0.01)
    assert paired_auc_gap(a, b, resamples=10).mean == pytest.approx(-22.5)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(a=np.zeros(3), b=np.zeros(4)), "one shape"),
        (dict(a=np.zeros((2, 0)), b=np.zeros((2, 0))), "no instance"),
        (dict(a=np.zeros(3), b=-np.ones(3)), ">= 0"),
        (dict(a=np.zeros(3), b=np.zeros(3), resamples=0), "resamples"),
        (dict(a=np.zeros(3), b=np.zeros(3), level=1.0), "level"),
        (dict(a=np.zeros(3), b=np.zeros(3), max_threshold=0.0), "max_threshold"),
    ],
)
def test_bad_arguments_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        paired_auc_gap(**kwargs)
