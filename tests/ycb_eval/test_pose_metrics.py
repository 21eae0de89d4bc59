"""ycb_eval.pose_metrics: ADD / ADD-S, the VOCap AUC, symmetric objects, the summary."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation as SciRotation

from ycb_eval.pose_metrics import (
    FEW_INSTANCES,
    FEW_NOTE,
    PoseRecord,
    accuracy_curve,
    add,
    add_batch,
    add_s,
    add_s_batch,
    auc,
    format_rotation_table,
    format_table,
    lt_2cm,
    random_rotation_control,
    rotation_error_deg,
    score_cell,
    summarize,
)
from ycb_tools.registry import class_name, symmetric_class_list


def _random_pose(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    R = SciRotation.random(random_state=rng).as_matrix()
    t = rng.uniform(-0.1, 0.1, 3) + [0.0, 0.0, 0.8]
    return R, t


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _slow_add(R_e, t_e, R_g, t_g, points) -> float:
    total = 0.0
    for x in points:
        e = [sum(R_e[i][j] * x[j] for j in range(3)) + t_e[i] for i in range(3)]
        g = [sum(R_g[i][j] * x[j] for j in range(3)) + t_g[i] for i in range(3)]
        total += math.sqrt(sum((e[i] - g[i]) ** 2 for i in range(3)))
    return total / len(points)


def _slow_add_s(R_e, t_e, R_g, t_g, points) -> float:
    posed_e = [R_e @ x + t_e for x in points]
    total = 0.0
    for x in points:
        g = R_g @ x + t_g
        total += min(math.sqrt(float(np.sum((g - e) ** 2))) for e in posed_e)
    return total / len(points)


def _linear_auc(d) -> float:
    """100 * mean(max(0, 1 - d / 0.1)), inf -> 0: the exact area under the accuracy curve."""
    d = np.asarray(d, dtype=np.float64)
    return float(100.0 * np.mean(np.clip(1.0 - d / 0.1, 0.0, None)))


# --------------------------------------------------------------------------------------------
# ADD / ADD-S


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_add_and_add_s_match_slow_versions(seed):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-0.05, 0.05, (60, 3))
    R_g, t_g = _random_pose(rng)
    R_e, t_e = _random_pose(rng)
    assert add(R_e, t_e, R_g, t_g, points) == pytest.approx(
        _slow_add(R_e, t_e, R_g, t_g, points), rel=1e-12
    )
    assert add_s(R_e, t_e, R_g, t_g, points) == pytest.approx(
        _slow_add_s(R_e, t_e, R_g, t_g, points), rel=1e-12
    )


def test_add_s_direction_is_gt_to_estimate():
    # The estimate collapses every model point onto the origin (the first model point): from each
    # GT point the nearest estimated point is the origin, mean (0 + 0.1 + 0.2) / 3.
    points = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.2, 0.0]])
    eye = np.eye(3)
    zero = np.zeros(3)
    collapse = np.zeros((3, 3))
    assert add_s(collapse, zero, eye, zero, points) == pytest.approx((0.0 + 0.1 + 0.2) / 3)
    # Swapped, the GT points all sit at the origin, where an estimated point lies: 0.
    assert add_s(eye, zero, collapse, zero, points) == pytest.approx(0.0)


def test_add_s_never_exceeds_add():
    rng = np.random.default_rng(3)
    points = rng.normal(size=(200, 3)) * 0.03
    for _ in range(10):
        R_g, t_g = _random_pose(rng)
        R_e = SciRotation.from_rotvec(rng.normal(size=3) * 0.3).as_matrix() @ R_g
        t_e = t_g + rng.normal(size=3) * 0.01
        assert add_s(R_e, t_e, R_g, t_g, points) <= add(R_e, t_e, R_g, t_g, points) + 1e-15


def test_perfect_estimate():
    rng = np.random.default_rng(4)
    points = rng.uniform(-0.05, 0.05, (100, 3))
    R, t = _random_pose(rng)
    assert add(R, t, R, t, points) == 0.0
    assert add_s(R, t, R, t, points) == 0.0
    d = np.zeros(7)
    assert auc(d) == pytest.approx(100.0, abs=1e-12)
    assert lt_2cm(d) == 100.0


def test_pure_translation_error_is_its_length():
    points = np.random.default_rng(5).normal(size=(50, 3))
    R = np.eye(3)
    assert add(R, [0.03, 0.04, 0.0], R, [0.0, 0.0, 0.0], points) == pytest.approx(0.05)
    # bop_toolkit's (3, 1) translation columns are accepted.
    assert add(R, [[0.03], [0.04], [0.0]], R, np.zeros((3, 1)), points) == pytest.approx(0.05)


def test_cylinder_rotated_by_its_symmetry():
    # A cylinder surface about z, 2N angles: rotating by pi about z maps the set onto itself.
    angles = np.arange(40) * (2 * np.pi / 40)
    heights = np.linspace(-0.05, 0.05, 5)
    radius = 0.04
    a, h = np.meshgrid(angles, heights)
    points = np.stack([radius * np.cos(a), radius * np.sin(a), h], axis=-1).reshape(-1, 3)
    R_g, t_g = _random_pose(np.random.default_rng(6))
    R_e = R_g @ _rot_z(np.pi)
    assert add_s(R_e, t_g, R_g, t_g, points) < 1e-12
    # Every point moves to the diametrically opposite one: ADD is the diameter.
    assert add(R_e, t_g, R_g, t_g, points) == pytest.approx(2 * radius)


def test_box_like_set_with_twofold_symmetry():
    rng = np.random.default_rng(7)
    half = rng.uniform(-0.05, 0.05, (30, 3))
    points = np.concatenate([half, half * [-1.0, -1.0, 1.0]])  # exactly closed under Rz(pi)
    R_g, t_g = _random_pose(rng)
    R_e = R_g @ np.diag([-1.0, -1.0, 1.0])
    assert add_s(R_e, t_g, R_g, t_g, points) < 1e-12
    assert add(R_e, t_g, R_g, t_g, points) > 0.01


def test_batch_versions_match_scalar():
    rng = np.random.default_rng(8)
    points = rng.uniform(-0.05, 0.05, (80, 3))
    poses_g = [_random_pose(rng) for _ in range(5)]
    poses_e = [_random_pose(rng) for _ in range(5)]
    R_g = np.stack([p[0] for p in poses_g])
    t_g = np.stack([p[1] for p in poses_g])
    R_e = np.stack([p[0] for p in poses_e])
    t_e = np.stack([p[1] for p in poses_e])
    got_add = add_batch(R_e, t_e, R_g, t_g, points)
    got_add_s = add_s_batch(R_e, t_e, R_g, t_g, points)
    assert got_add.shape == (5,) and got_add_s.shape == (5,)
    for k in range(5):
        assert got_add[k] == pytest.approx(add(R_e[k], t_e[k], R_g[k], t_g[k], points), rel=1e-12)
        assert got_add_s[k] == pytest.approx(
            add_s(R_e[k], t_e[k], R_g[k], t_g[k], points), rel=1e-12
        )
    assert np.all(got_add_s <= got_add + 1e-15)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"R_est": np.eye(4)}, "R_est"),
        ({"R_gt": np.eye(3)[:2]}, "R_gt"),
        ({"t_est": np.zeros(4)}, "t_est"),
        ({"t_gt": np.zeros((3, 2))}, "t_gt"),
        ({"points": np.zeros((5, 2))}, "points"),
        ({"points": np.zeros((0, 3))}, "points"),
        ({"points": np.zeros(3)}, "points"),
        ({"R_est": np.full((3, 3), np.nan)}, "R_est"),
    ],
)
@pytest.mark.parametrize("fn", [add, add_s])
def test_shape_validation(fn, kwargs, name):
    args = {
        "R_est": np.eye(3),
        "t_est": np.zeros(3),
        "R_gt": np.eye(3),
        "t_gt": np.zeros(3),
        "points": np.zeros((4, 3)),
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        fn(**args)


@pytest.mark.parametrize("fn", [add_batch, add_s_batch])
def test_batch_shape_validation(fn):
    R = np.stack([np.eye(3)] * 2)
    t = np.zeros((2, 3))
    points = np.zeros((4, 3))
    fn(R, t, R, t, points)  # valid
    with pytest.raises(ValueError, match="R_gt"):
        fn(R, t, R[:1], t, points)
    with pytest.raises(ValueError, match="t_est"):
        fn(R, np.zeros((3, 3)), R, t, points)
    with pytest.raises(ValueError, match="R_est"):
        fn(np.eye(3), t, R, t, points)
    with pytest.raises(ValueError, match="points"):
        fn(R, t, R, t, np.zeros((4, 3, 1)))


# --------------------------------------------------------------------------------------------
# AUC, <2cm, accuracy curve


def test_auc_hand_computed():
    # n = 2, d = (0.02, 0.04): mrec = [0, .02, .04, .1], mpre = [0, .5, 1, 1]
    # area = .02 * .5 + .02 * 1 + .06 * 1 = .09 -> x10 -> 90 %.
    assert auc([0.04, 0.02]) == pytest.approx(90.0, abs=1e-12)
    # Ties: n = 4 all at 0.05: steps [0, .05] at 1/4 and [.05, .1] at 1 -> 62.5 %.
    assert auc([0.05] * 4) == pytest.approx(62.5, abs=1e-12)
    # Above the threshold counts as missed; exactly at it does not change the area.
    assert auc([0.02, 0.5]) == pytest.approx(100 * (0.02 * 0.5 + 0.08 * 0.5) / 0.1)
    assert auc([0.1]) == pytest.approx(100.0)
    assert auc([0.2, np.inf]) == 0.0


def test_auc_constant_distance_is_about_half():
    n = 1000
    assert auc(np.full(n, 0.05)) == pytest.approx(50.0, abs=100.0 / n)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_auc_against_linear_formula(seed):
    rng = np.random.default_rng(seed)
    n = 300
    d = rng.uniform(0.0, 0.15, n)
    d[rng.random(n) < 0.1] = np.inf
    got = auc(d)
    assert abs(got - _linear_auc(d)) <= 100.0 / n
    # The exact offset: the toolbox's right-endpoint step adds max(finite d <= 0.1) / (n * 0.1).
    kept = d[d <= 0.1]
    assert got == pytest.approx(_linear_auc(d) + 100.0 * kept.max() / (n * 0.1), abs=1e-9)


def test_missed_detections_lower_auc_by_their_share():
    rng = np.random.default_rng(9)
    d = rng.uniform(0.0, 0.08, 40)
    base = auc(d)
    assert base > 0
    with_missed = auc(np.concatenate([d, np.full(10, np.inf)]))
    assert with_missed == pytest.approx(base * 40 / 50, rel=1e-12)
    # NaN counts as missed too.
    assert auc(np.concatenate([d, np.full(10, np.nan)])) == pytest.approx(with_missed)
    assert lt_2cm([0.01, 0.03, np.inf, np.nan]) == 25.0


def test_auc_max_threshold():
    # With a 0.2 m threshold, d = 0.1 sits half way: n = 1 -> steps [0, .1] at 1, [.1, .2] at 1.
    assert auc([0.1], max_threshold=0.2) == pytest.approx(100.0)
    assert auc([0.1, np.inf], max_threshold=0.2) == pytest.approx(50.0)
    assert auc([0.15]) == 0.0


def test_lt_2cm_is_strict():
    assert lt_2cm([0.0199, 0.02, 0.021, 0.001]) == 50.0


def test_empty_and_invalid_distances_raise():
    for fn in (auc, lt_2cm, accuracy_curve):
        with pytest.raises(ValueError, match="empty"):
            fn([])
    with pytest.raises(ValueError, match="negative"):
        auc([0.01, -0.01])
    with pytest.raises(ValueError, match="1-D"):
        auc(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="max_threshold"):
        auc([0.01], max_threshold=0.0)


def test_accuracy_curve():
    thresholds, accuracy = accuracy_curve([0.0, 0.015, 0.045, np.inf], num=11)
    np.testing.assert_allclose(thresholds, np.linspace(0.0, 0.1, 11))
    np.testing.assert_allclose(accuracy, [25, 25, 50, 50, 50, 75, 75, 75, 75, 75, 75])
    # Its trapezoid area approaches the AUC for many instances.
    d = np.random.default_rng(10).uniform(0.0, 0.1, 2000)
    t, acc = accuracy_curve(d, num=1001)
    area = float(np.sum((acc[1:] + acc[:-1]) / 2 * np.diff(t)) / 0.1)
    assert area == pytest.approx(auc(d), abs=0.2)


# --------------------------------------------------------------------------------------------
# summarize / format_table


def _records() -> list[PoseRecord]:
    # Class 1 (asymmetric): 4 good instances. Class 13 (bowl, symmetric): 1 bad + 1 missed.
    return [
        PoseRecord(1, add=0.010, add_s=0.005),
        PoseRecord(1, add=0.020, add_s=0.010),
        PoseRecord(1, add=0.030, add_s=0.015),
        PoseRecord(1, add=0.040, add_s=0.030),
        PoseRecord(13, add=0.090, add_s=0.060),
        PoseRecord(13, add=math.inf, add_s=math.inf),
    ]


def test_summarize_pooled_all_and_mean_of_classes():
    records = _records()
    symmetric = symmetric_class_list("posecnn").class_ids
    assert 13 in symmetric and 1 not in symmetric
    s = summarize(records, symmetric)
    assert list(s) == [class_name(1), class_name(13), "ALL", "MEAN"]

    can, bowl = s["002_master_chef_can"], s["024_bowl"]
    assert can["n"] == 4 and bowl["n"] == 2
    adds = [r.add for r in records]
    adis = [r.add_s for r in records]
    assert can["add_auc"] == pytest.approx(auc(adds[:4]))
    assert can["add_s_auc"] == pytest.approx(auc(adis[:4]))
    assert can["add_or_s_auc"] == pytest.approx(auc(adds[:4]))  # asymmetric: ADD
    assert bowl["add_or_s_auc"] == pytest.approx(auc(adis[4:]))  # symmetric: ADD-S
    assert can["add_s_lt_2cm"] == 75.0 and bowl["add_s_lt_2cm"] == 0.0

    # ALL: one curve over all 6 instances, each with its own class's metric.
    pooled_add_or_s = adds[:4] + adis[4:]
    assert s["ALL"]["n"] == 6
    assert s["ALL"]["add_auc"] == pytest.approx(auc(adds))
    assert s["ALL"]["add_s_auc"] == pytest.approx(auc(adis))
    assert s["ALL"]["add_or_s_auc"] == pytest.approx(auc(pooled_add_or_s))
    assert s["ALL"]["add_s_lt_2cm"] == pytest.approx(50.0)

    # MEAN: the mean of the two classes, which differs from the pooled value here.
    for key in ("add_auc", "add_s_auc", "add_or_s_auc", "add_s_lt_2cm"):
        assert s["MEAN"][key] == pytest.approx((can[key] + bowl[key]) / 2)
    assert s["MEAN"]["add_s_auc"] != pytest.approx(s["ALL"]["add_s_auc"], abs=1.0)
    assert s["MEAN"]["add_s_lt_2cm"] == pytest.approx(37.5)
    assert s["MEAN"]["n"] == 6


def test_summarize_symmetric_ids_choose_add_s():
    records = _records()
    none_symmetric = summarize(records, ())
    all_symmetric = summarize(records, (1, 13))
    for name in ("002_master_chef_can", "024_bowl", "ALL"):
        assert none_symmetric[name]["add_or_s_auc"] == pytest.approx(
            none_symmetric[name]["add_auc"]
        )
        assert all_symmetric[name]["add_or_s_auc"] == pytest.approx(
            all_symmetric[name]["add_s_auc"]
        )
    assert none_symmetric["ALL"]["add_or_s_auc"] < all_symmetric["ALL"]["add_or_s_auc"]


def test_summarize_custom_names_and_errors():
    records = [PoseRecord(2, 0.01, 0.01), PoseRecord(1, 0.02, 0.01)]
    s = summarize(records, (), class_names=["cube", "mug"])
    assert list(s) == ["cube", "mug", "ALL", "MEAN"]
    with pytest.raises(ValueError, match="class id 3"):
        summarize([PoseRecord(3, 0.01, 0.01)], (), class_names=["cube", "mug"])
    with pytest.raises(ValueError, match="empty"):
        summarize([], ())
    with pytest.raises(ValueError, match="reserved"):
        summarize(records, (), class_names=["ALL", "mug"])


def test_rotation_error_deg():
    R = SciRotation.from_euler("xyz", [10, 20, 30], degrees=True).as_matrix()
    turn = SciRotation.from_rotvec([0, 0, np.deg2rad(75)]).as_matrix()
    assert rotation_error_deg(R, R) == pytest.approx(0.0, abs=1e-5)
    assert rotation_error_deg(R, R @ turn) == pytest.approx(75.0)
    assert rotation_error_deg(np.eye(3), np.diag([1.0, -1.0, -1.0])) == pytest.approx(180.0)
    with pytest.raises(ValueError, match="R_est must have shape"):
        rotation_error_deg(np.eye(4), np.eye(3))


def test_random_rotation_control_is_what_translation_alone_scores():
    rng = np.random.default_rng(0)
    sphere = rng.normal(size=(2000, 3))
    sphere = 0.05 * sphere / np.linalg.norm(sphere, axis=1, keepdims=True)
    rod = np.stack([np.linspace(-0.1, 0.1, 200), np.zeros(200), np.zeros(200)], 1)
    t = np.array([0.0, 0.0, 0.8])
    a_sphere = random_rotation_control(t, np.eye(3), t, sphere, np.random.default_rng(5))
    a_rod = random_rotation_control(t, np.eye(3), t, rod, np.random.default_rng(5))
    assert a_sphere[1] < 0.004 < 0.02 < a_sphere[0]  # a sphere forgives any rotation in ADD-S
    assert a_rod[1] > 0.01  # a rod does not
    assert a_rod == random_rotation_control(t, np.eye(3), t, rod, np.random.default_rng(5))


def test_summarize_rotation_and_control_over_the_asymmetric_classes():
    inf = math.inf
    records = [
        PoseRecord(1, 0.01, 0.005, "", 10.0, 0.05, 0.02),
        PoseRecord(1, 0.02, 0.01, "", 50.0, 0.06, 0.03),
        PoseRecord(1, inf, inf, "", inf, inf, inf),  # missed: the worst rotation
        PoseRecord(13, 0.03, 0.01, "", 170.0, 0.04, 0.01),  # the bowl: symmetric
    ]
    s = summarize(records, (13,))
    can, bowl, pooled = s["002_master_chef_can"], s["024_bowl"], s["ALL"]
    assert can["rotation_median_deg"] == 50.0 and can["rotation_lt_45deg"] == pytest.approx(100 / 3)
    assert bowl["rotation_median_deg"] is None and bowl["add_auc_asymmetric"] is None
    assert pooled["rotation_median_deg"] == 50.0 and pooled["n_asymmetric"] == 3
    assert pooled["add_auc_asymmetric"] == pytest.approx(auc([0.01, 0.02, inf]))
    assert pooled["control_add_s_auc"] == pytest.approx(auc([0.02, 0.03, inf, 0.01]))
    assert pooled["control_add_or_s_auc"] == pytest.approx(auc([0.05, 0.06, inf, 0.01]))
    assert s["MEAN"]["rotation_median_deg"] == 50.0  # the classes that have one
    assert s["MEAN"]["control_add_s_auc"] == pytest.approx(
        (can["control_add_s_auc"] + bowl["control_add_s_auc"]) / 2
    )
    # records without rotation figures (e.g. older results) have none
    plain = summarize([PoseRecord(1, 0.01, 0.01)], ())
    assert plain["ALL"]["rotation_median_deg"] is None
    assert plain["ALL"]["control_add_s_auc"] is None and plain["MEAN"]["control_add_s_auc"] is None


def test_format_rotation_table():
    records = [PoseRecord(1, 0.01, 0.005, "", 20.0, 0.05, 0.02)] * 10 + [
        PoseRecord(13, 0.03, 0.01, "", 170.0, 0.04, 0.01)
    ]
    s = summarize(records, (13,))
    lines = format_rotation_table(s).splitlines()
    assert lines[0].startswith("| object | ADD AUC | rotation error, median (deg) |")
    can = s["002_master_chef_can"]
    assert lines[2] == (
        f"| 002_master_chef_can | {can['add_auc_asymmetric']:.1f} | 20 | 100.0 | "
        f"{can['control_add_s_auc']:.1f} | {can['control_add_or_s_auc']:.1f} | 10 |"
    )
    assert lines[3].startswith("| 024_bowl | - | - | - | (")  # symmetric, and 1 instance
    assert lines[4].startswith("| ALL |") and lines[5].startswith("| MEAN |")
    old = {"ALL": {"n": 3, "add_s_auc": 1.0}}  # a summary written before these figures
    assert format_rotation_table(old).splitlines()[2] == "| ALL | - | - | - | - | - | 3 |"


def test_format_table():
    s = summarize(_records(), symmetric_class_list().class_ids)
    table = format_table(s)
    lines = table.strip().splitlines()
    assert lines[0].startswith("| object | ADD-S AUC | ADD(-S) AUC | <2cm | n |")
    assert len(lines) == 2 + 4 + 2
    assert lines[2].startswith("| 002_master_chef_can |")
    assert lines[3].startswith("| 024_bowl |")
    assert lines[4].startswith("| ALL |") and lines[5].startswith("| MEAN |")
    can = s["002_master_chef_can"]
    # 4 instances: shown in parentheses, with the note under the table
    cells = f"({can['add_s_auc']:.1f}) | ({can['add_or_s_auc']:.1f}) | (75.0)"
    row = f"| 002_master_chef_can | {cells} | 4 |"
    assert lines[2] == row
    assert lines[4].endswith("| (50.0) | 6 |")  # ALL of 6 instances: marked too
    assert lines[7] == FEW_NOTE


def test_format_table_marks_only_classes_under_ten_instances():
    records = [PoseRecord(1, 0.01, 0.01)] * FEW_INSTANCES + [PoseRecord(13, 0.01, 0.01)] * 9
    summary = summarize(records, ())
    lines = format_table(summary).splitlines()
    a = summary["002_master_chef_can"]["add_s_auc"]
    assert lines[2] == f"| 002_master_chef_can | {a:.1f} | {a:.1f} | 100.0 | 10 |"
    b = summary["024_bowl"]["add_s_auc"]
    assert lines[3] == f"| 024_bowl | ({b:.1f}) | ({b:.1f}) | (100.0) | 9 |"
    assert "(" not in lines[4] + lines[5]  # ALL and MEAN of 19 instances
    assert score_cell(90.0, 10) == "90.0" and score_cell(90.0, 9) == "(90.0)"
