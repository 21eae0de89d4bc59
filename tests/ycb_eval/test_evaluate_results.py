"""Scoring given estimates (``densefusion_sym.evaluate``): best-of-class, extra classes, and the
checks of results read from JSON."""

from __future__ import annotations

import numpy as np
import pytest

from densefusion_sym.estimator import ObjectPose
from densefusion_sym.evaluate import evaluate_results, object_pose_from_dict, result_path


def _frame_list(tmp_path, *names):
    path = tmp_path / "list.txt"
    path.write_text("\n".join(names) + "\n")
    return path


def test_the_most_confident_estimate_of_a_class_is_scored(ycb_sample_root, tmp_path):
    from ycb_tools.reader import YCBVideo

    frame = YCBVideo(ycb_sample_root).frame("0000/000001")
    found = []
    for cid in frame.class_ids:
        R, t = frame.R(cid), frame.t(cid)
        found.append(ObjectPose(cid, "", R, t, np.array([1.0, 0, 0, 0]), 0.9))
        found.append(ObjectPose(cid, "", R, t + 0.5, np.array([1.0, 0, 0, 0]), 0.1))  # worse
    found.append(ObjectPose(1, "", np.eye(3), np.ones(3), np.array([1.0, 0, 0, 0]), 1.0))  # extra
    found.append(ObjectPose(frame.class_ids[0], "", reason="too small"))  # not estimated
    ev = evaluate_results(
        {"0000/000001": found}, ycb_sample_root, _frame_list(tmp_path, "0000/000001")
    )
    assert ev.summary["ALL"]["n"] == 3 and ev.summary["ALL"]["add_auc"] == pytest.approx(100.0)
    assert "002_master_chef_can" not in ev.summary  # estimates of absent classes are not scored
    assert len(ev.estimates["data/0000/000001"]) == 8 and ev.times == {}
    with pytest.raises(ValueError, match="no results for frame data/0000/000002"):
        evaluate_results(
            {"0000/000001": found},
            ycb_sample_root,
            _frame_list(tmp_path, "0000/000001", "0000/000002"),
        )


def test_object_pose_from_dict_checks_its_fields(tmp_path):
    R = np.eye(3)
    o = object_pose_from_dict({"class_id": 13, "R": R.tolist(), "t": [0, 0, 1], "confidence": 0.5})
    assert o.estimated and o.name == "class_13" and np.allclose(o.quaternion_wxyz, [1, 0, 0, 0])
    assert object_pose_from_dict({"class_id": 2, "estimated": False}).estimated is False
    bad = [
        ({"R": R.tolist(), "t": [0, 0, 1]}, "class_id"),
        ({"class_id": 1, "R": [[1, 0], [0, 1]], "t": [0, 0, 1]}, "3x3"),
        ({"class_id": 1, "R": (2 * R).tolist(), "t": [0, 0, 1]}, "not a rotation"),
        ({"class_id": 1, "R": (-R).tolist(), "t": [0, 0, 1]}, "not a rotation"),
        ({"class_id": 1, "R": R.tolist(), "t": [0, 0, float("nan")]}, "finite"),
        (
            {"class_id": 1, "R": R.tolist(), "t": [0, 0, 1], "symmetries": [{"type": "x"}]},
            "symmetry",
        ),
    ]
    for d, match in bad:
        with pytest.raises(ValueError, match=match):
            object_pose_from_dict(d, "f.json: objects[0]")
    assert result_path(tmp_path, "0048/000001") == tmp_path / "data/0048/000001.json"
