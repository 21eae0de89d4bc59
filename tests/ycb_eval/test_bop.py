"""ycb_eval.bop: the ycbv model translation, the pose conversion, ids and the BOP19 CSV."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation as ScipyRotation

from ycb_eval.bop import (
    BOP_CSV_HEADER,
    BOPRow,
    bop_row,
    bop_rows,
    bop_translation_mm,
    format_bop_csv,
    image_id,
    image_ids,
    to_bop_pose,
)
from ycb_tools import registry
from ycb_tools.reader import read_points_xyz


def test_translation_matches_bop_ycbv_for_all_21_objects(shared_data, ycb_sample_root):
    facts = shared_data / "bop_ycbv_facts" / "bop_ycbv_translations_mm.json"
    if not facts.exists():
        pytest.skip(f"{facts} not found")
    expected = json.loads(facts.read_text())["translations_mm"]
    assert set(expected) == set(registry.CLASS_NAMES)
    for name in registry.CLASS_NAMES:
        points = read_points_xyz(ycb_sample_root / "models" / name / "points.xyz")
        T = bop_translation_mm(points)
        np.testing.assert_allclose(T, expected[name], atol=0.5, err_msg=name)


def test_pose_round_trip_in_the_bop_frame():
    rng = np.random.default_rng(0)
    x = rng.uniform(-0.1, 0.1, (50, 3))  # model points, metres
    T = bop_translation_mm(x)
    assert np.allclose(T, -1000 * (x.min(0) + x.max(0)) / 2)
    R = ScipyRotation.random(random_state=1).as_matrix()
    t = np.array([0.05, -0.02, 0.9])
    R_bop, t_bop = to_bop_pose(R, t, T)
    x_bop = 1000 * x + T
    np.testing.assert_allclose(x_bop @ R_bop.T + t_bop, 1000 * (x @ R.T + t), atol=1e-9)
    assert np.array_equal(R_bop, R)
    with pytest.raises(ValueError, match="t must"):
        to_bop_pose(R, [1.0, 2.0], T)
    with pytest.raises(ValueError, match="model_points"):
        bop_translation_mm(np.zeros((0, 3)))


def test_image_ids_from_frame_names():
    assert image_id("data/0048/000001") == (48, 1)
    assert image_id("0059/001234") == (59, 1234)
    assert image_id("data/0048/000001-color.png") == (48, 1)
    assert image_id("data_syn/000123") == (0, 123)
    with pytest.raises(ValueError, match="no BOP scene"):
        image_id("mine/frame_a")
    assert image_ids(["data/0048/000001", "0048/000002"]) == {
        "data/0048/000001": (48, 1),
        "0048/000002": (48, 2),
    }
    with pytest.raises(ValueError, match="both map"):
        image_ids(["data/0000/000005", "data_syn/000005"])


def test_csv_layout_and_values():
    R = ScipyRotation.random(random_state=2).as_matrix()
    T = np.array([1.0, -2.0, 3.0])
    rows = [
        bop_row("data/0049/000010", 13, 0.25, R, [0.1, 0.2, 0.7], T, time=0.5),
        bop_row("data/0048/000001", 2, 0.9, np.eye(3), [0.0, 0.0, 1.0], T),
        BOPRow(48, 1, 2, 0.95, np.eye(3), np.zeros(3)),
    ]
    lines = format_bop_csv(rows).splitlines()
    assert lines[0] == BOP_CSV_HEADER == "scene_id,im_id,obj_id,score,R,t,time"
    assert len(lines) == 4
    fields = [line.split(",") for line in lines[1:]]
    assert all(len(f) == 7 for f in fields)
    # sorted by scene, image, object, then descending score
    assert [(f[0], f[1], f[2], f[3]) for f in fields] == [
        ("48", "1", "2", "0.95"),
        ("48", "1", "2", "0.9"),
        ("49", "10", "13", "0.25"),
    ]
    assert fields[1][6] == "-1" and float(fields[2][6]) == 0.5
    R_read = np.array(fields[2][4].split(), dtype=float).reshape(3, 3)
    t_read = np.array(fields[2][5].split(), dtype=float)
    assert np.array_equal(R_read, R)  # row-major, exact
    np.testing.assert_allclose(t_read, 1000 * np.array([0.1, 0.2, 0.7]) - R @ T, atol=1e-9)
    np.testing.assert_allclose(np.array(fields[1][5].split(), dtype=float), [-1, 2, 997])
    with pytest.raises(ValueError, match="finite"):
        format_bop_csv([BOPRow(48, 1, 2, float("nan"), np.eye(3), np.zeros(3))])


def test_bop_rows_of_estimates():
    points = {13: np.array([[0.0, 0.0, 0.0], [0.02, 0.04, 0.06]])}  # T = (-10, -20, -30) mm
    est = SimpleNamespace(
        class_id=13, R=np.eye(3), t=np.array([0.0, 0.0, 1.0]), confidence=0.7, estimated=True
    )
    missed = SimpleNamespace(class_id=13, R=None, t=None, confidence=0.0, estimated=False)
    rows = bop_rows(
        {"data/0050/000007": [est, missed], "0051/000001": []},
        points.__getitem__,
        {"data/0050/000007": 0.25},
    )
    assert len(rows) == 1
    r = rows[0]
    assert (r.scene_id, r.im_id, r.obj_id, r.score, r.time) == (50, 7, 13, 0.7, 0.25)
    np.testing.assert_allclose(r.t, [10.0, 20.0, 1030.0])
    with pytest.raises(ValueError, match="both map"):
        bop_rows({"data/0000/000001": [est], "data_syn/000001": [est]}, points.__getitem__)
