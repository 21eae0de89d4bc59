"""densefusion_sym.evaluate: scoring an estimator or given estimates, and reading results."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from densefusion_sym.estimator import ObjectPose
from densefusion_sym.evaluate import (
    best_estimates,
    control_rng,
    evaluate_poses,
    evaluate_results,
    frame_records,
    mask_path,
    object_pose_from_dict,
    read_results,
    result_path,
)
from ycb_tools.reader import YCBVideo

IDENTITY_Q = np.array([1.0, 0, 0, 0])


def _frame_list(tmp_path, *names):
    path = tmp_path / "list.txt"
    path.write_text("\n".join(names) + "\n")
    return path


# --------------------------------------------------------------------------------------------
# evaluate_poses: the trained run on its own held-out frames


@pytest.fixture(scope="module")
def evaluation(trained_estimator, trained_run):
    root = trained_run.root
    return root, evaluate_poses(trained_estimator, root, root / "image_sets/test.txt")


def test_every_gt_instance_of_the_listed_frames_is_a_record(evaluation):
    root, ev = evaluation
    test_frames = YCBVideo(root)
    n_gt = sum(len(test_frames.frame(f).class_ids) for f in ev.estimates)
    assert len(ev.records) == n_gt == ev.summary["ALL"]["n"]
    listed = (root / "image_sets/test.txt").read_text().split()
    assert len(ev.estimates) == len(listed)


def test_scores_are_percentages(evaluation):
    summary = evaluation[1].summary
    assert all(0 <= summary["ALL"][k] <= 100 for k in ("add_auc", "add_s_auc", "add_s_lt_2cm"))


def test_add_s_never_exceeds_add(evaluation):
    assert all(r.add_s <= r.add + 1e-12 for r in evaluation[1].records)


def test_every_frame_is_timed(evaluation):
    ev = evaluation[1]
    assert set(ev.times) == set(ev.estimates) and all(t > 0 for t in ev.times.values())


# --------------------------------------------------------------------------------------------
# evaluate_results: estimates given as a mapping


@pytest.fixture(scope="module")
def given(ycb_sample_root, tmp_path_factory):
    """Estimates of real frame 0000/000001 (each GT pose at 0.9, a worse one at 0.1, an
    estimate of an absent class, one not estimated) and their evaluation."""
    frame = YCBVideo(ycb_sample_root).frame("0000/000001")
    found = []
    for cid in frame.class_ids:
        R, t = frame.R(cid), frame.t(cid)
        found.append(ObjectPose(cid, "", R, t, IDENTITY_Q, 0.9))
        found.append(ObjectPose(cid, "", R, t + 0.5, IDENTITY_Q, 0.1))  # worse
    found.append(ObjectPose(1, "", np.eye(3), np.ones(3), IDENTITY_Q, 1.0))  # extra
    found.append(ObjectPose(frame.class_ids[0], "", reason="too small"))  # not estimated
    list_file = _frame_list(tmp_path_factory.mktemp("given"), "0000/000001")
    ev = evaluate_results({"0000/000001": found}, ycb_sample_root, list_file)
    return found, ev


def test_the_most_confident_estimate_of_a_class_is_scored(given):
    ev = given[1]
    assert ev.summary["ALL"]["n"] == 3 and ev.summary["ALL"]["add_auc"] == pytest.approx(100.0)
    assert all(r.add == pytest.approx(0.0, abs=1e-9) for r in ev.records)


def test_estimates_of_absent_classes_are_kept_but_not_scored(given):
    ev = given[1]
    assert "002_master_chef_can" not in ev.summary
    assert len(ev.estimates["data/0000/000001"]) == 8 and ev.times == {}


def test_a_listed_frame_without_results_is_an_error(given, ycb_sample_root, tmp_path):
    with pytest.raises(ValueError, match="no results for frame data/0000/000002"):
        evaluate_results(
            {"0000/000001": given[0]},
            ycb_sample_root,
            _frame_list(tmp_path, "0000/000001", "0000/000002"),
        )


def test_a_results_folder_is_read_per_frame(ycb_sample_root, tmp_path):
    frame = YCBVideo(ycb_sample_root).frame("0000/000001")
    objects = [{"class_id": c, "R": frame.R(c).tolist(), "t": frame.t(c).tolist()}
               for c in frame.class_ids[:2]]  # fmt: skip
    path = result_path(tmp_path / "res", "0000/000001")
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({"objects": objects}))
    ev = evaluate_results(tmp_path / "res", ycb_sample_root, _frame_list(tmp_path, "0000/000001"))
    adds = [r.add for r in ev.records]
    assert len(adds) == 3 and adds[:2] == pytest.approx([0.0, 0.0], abs=1e-9)
    assert math.isinf(adds[2])  # the third object has no estimate: missed


# --------------------------------------------------------------------------------------------
# Scoring one frame


def test_best_estimates_keep_the_most_confident_estimated_pose():
    a = ObjectPose(3, "", np.eye(3), np.zeros(3), IDENTITY_Q, 0.4)
    b = ObjectPose(3, "", np.eye(3), np.ones(3), IDENTITY_Q, 0.7)
    missed = ObjectPose(4, "", reason="x")
    best = best_estimates([a, b, missed])
    assert set(best) == {3} and best[3] is b


def test_frame_records_are_inf_for_a_missed_class(ycb_sample_root):
    dataset = YCBVideo(ycb_sample_root)
    frame = dataset.frame("0000/000001")
    first = frame.class_ids[0]
    shifted = ObjectPose(first, "", frame.R(first), frame.t(first) + [0.0, 0.0, 0.01],
                         IDENTITY_Q, 1.0)  # fmt: skip
    records = frame_records(frame, [shifted], dataset.model_points)
    assert [r.class_id for r in records] == list(frame.class_ids)
    assert records[0].add == pytest.approx(0.01) and records[0].add_s <= records[0].add + 1e-12
    assert all(math.isinf(r.add) and math.isinf(r.add_s) for r in records[1:])
    assert {r.frame for r in records} == {frame.name}


def test_frame_records_measure_rotation_and_the_random_rotation_control(ycb_sample_root):
    """A right rotation has rotation error 0; the control puts a random rotation at the same
    translation, fixed by the frame and class (the same in any run or list)."""
    dataset = YCBVideo(ycb_sample_root)
    frame = dataset.frame("0000/000001")
    c = frame.class_ids[0]  # 009_gelatin_box: a box, no rotation symmetry
    turned = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    right = ObjectPose(c, "", frame.R(c), frame.t(c), IDENTITY_Q, 1.0)
    wrong = ObjectPose(c, "", frame.R(c) @ turned, frame.t(c), IDENTITY_Q, 1.0)
    points = dataset.model_points
    (a, *missed), (b, *_) = (frame_records(frame, [p], points) for p in (right, wrong))
    assert a.rotation_deg == pytest.approx(0.0, abs=1e-4)
    assert b.rotation_deg == pytest.approx(30.0, abs=1e-4)
    assert a.control_add == b.control_add and a.control_add_s == b.control_add_s
    assert a.add_s < 1e-6 < 0.005 < a.control_add_s <= a.control_add  # random: off the box
    again = frame_records(frame, [right], dataset.model_points)[0]
    assert again.control_add == a.control_add
    assert all(math.isinf(r.rotation_deg) and math.isinf(r.control_add_s) for r in missed)
    assert control_rng("0000/000001", c).uniform() == control_rng("data/0000/000001", c).uniform()


# --------------------------------------------------------------------------------------------
# Reading results


def test_object_pose_from_dict_of_an_estimate():
    o = object_pose_from_dict(
        {"class_id": 13, "R": np.eye(3).tolist(), "t": [0, 0, 1], "confidence": 0.5}
    )
    assert o.estimated and o.name == "class_13" and np.allclose(o.quaternion_wxyz, [1, 0, 0, 0])
    assert o.confidence == 0.5 and o.t.tolist() == [0.0, 0.0, 1.0]


def test_object_pose_from_dict_computes_a_standardised_quaternion():
    """R = 90 degrees about z -> (cos 45, 0, 0, sin 45)."""
    R = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    o = object_pose_from_dict({"class_id": 1, "R": R, "t": [0, 0, 1]})
    np.testing.assert_allclose(o.quaternion_wxyz, [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-12)
    assert o.confidence == 0.0


def test_object_pose_from_dict_of_a_missed_object():
    o = object_pose_from_dict({"class_id": 2, "estimated": False})
    assert o.estimated is False and o.reason == "not estimated"


@pytest.mark.parametrize(
    "d, match",
    [
        ({"R": np.eye(3).tolist(), "t": [0, 0, 1]}, "class_id"),
        ({"class_id": 1, "R": [[1, 0], [0, 1]], "t": [0, 0, 1]}, "3x3"),
        ({"class_id": 1, "R": (2 * np.eye(3)).tolist(), "t": [0, 0, 1]}, "not a rotation"),
        ({"class_id": 1, "R": (-np.eye(3)).tolist(), "t": [0, 0, 1]}, "not a rotation"),
        ({"class_id": 1, "R": np.eye(3).tolist(), "t": [0, 0, float("nan")]}, "finite"),
        (
            {"class_id": 1, "R": np.eye(3).tolist(), "t": [0, 0, 1], "symmetries": [{"type": "x"}]},
            "symmetry",
        ),
    ],
    ids=["no class_id", "R 2x2", "R scaled", "R reflection", "t nan", "bad symmetry"],
)
def test_object_pose_from_dict_checks_its_fields(d, match):
    with pytest.raises(ValueError, match=match) as e:
        object_pose_from_dict(d, "f.json: objects[0]")
    assert str(e.value).startswith("f.json: objects[0]: ")


def test_read_results_names_the_file(tmp_path):
    path = tmp_path / "r.json"
    path.write_text('{"objects": [{"class_id": 2, "estimated": false}]}')
    assert [o.class_id for o in read_results(path)] == [2]
    path.write_text('{"found": []}')
    with pytest.raises(ValueError, match=r'r\.json.*expected \{"objects"'):
        read_results(path)
    path.write_text("{")
    with pytest.raises(ValueError, match="not valid JSON"):
        read_results(path)


def test_result_and_mask_paths(tmp_path):
    assert result_path(tmp_path, "0048/000001") == tmp_path / "data/0048/000001.json"
    assert mask_path(tmp_path, "0048/000001") == tmp_path / "data/0048/000001-label.png"
    assert mask_path(tmp_path, "data_syn/000123") == tmp_path / "data_syn/000123-label.png"
