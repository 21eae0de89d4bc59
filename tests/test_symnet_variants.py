"""scripts/symnet_variants.py: best F1 and time per object of predictor settings side by side."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def script(load_script):
    return load_script("symnet_variants")


def test_variants_are_parsed_into_predict_config_fields(script):
    assert script.parse_variant("bare=refine=False,plane_axes=False") == (
        "bare", {"refine": False, "plane_axes": False})  # fmt: skip
    name, changes = script.parse_variant("nm=refine_method=nelder-mead,refine_sample=200")
    assert name == "nm" and changes == {"refine_method": "nelder-mead", "refine_sample": 200}
    assert script.parse_variant("cap=refine_cap=0.005")[1] == {"refine_cap": 0.005}
    assert script.parse_variant("default=") == ("default", {})
    for bad, said in (("noequals", "NAME=FIELD=VALUE"), ("a=bogus=1", "'bogus=1'"),
                      ("a=refine=yes", "True or False")):  # fmt: skip
        with pytest.raises(ValueError, match=said):
            script.parse_variant(bad)


def test_scores_and_times_the_shipped_predictor_on_a_real_frame(
    script, ycb_sample_root: Path, tmp_path: Path
):
    listed = tmp_path / "one.txt"
    listed.write_text("0000/000001\n")
    out = tmp_path / "variants.json"
    argv = ["--root", str(ycb_sample_root), "--list", str(listed), "--time-objects", "1",
            "--repeats", "1", "--out", str(out), "bare=refine=False,plane_axes=False",
            "default="]  # fmt: skip
    assert script.main(argv) == 0
    result = json.loads(out.read_text())
    assert set(result) == {"bare", "default"}
    assert result["bare"]["objects"] == result["default"]["objects"] == 3
    assert result["bare"]["ratio"] == 1.0 and result["default"]["ms_per_object"] > 0
    assert 0.0 <= result["default"]["reflection_best_f1"] <= 1.0
    assert not list(tmp_path.glob("*.tmp"))


def test_a_bad_variant_exits_2_naming_it(script, tmp_path: Path, capsys):
    argv = ["--root", str(tmp_path), "--list", str(tmp_path / "x.txt"), "a=refine=maybe"]
    assert script.main(argv) == 2
    assert "refine takes True or False" in capsys.readouterr().err


def test_time_objects_0_scores_without_timing(
    script, ycb_sample_root: Path, tmp_path: Path, capsys
):
    listed = tmp_path / "one.txt"
    listed.write_text("0000/000001\n")
    out = tmp_path / "variants.json"
    argv = ["--root", str(ycb_sample_root), "--list", str(listed), "--time-objects", "0",
            "--out", str(out), "bare=refine=False,plane_axes=False"]  # fmt: skip
    assert script.main(argv) == 0
    result = json.loads(out.read_text())["bare"]
    assert result["objects"] == 3 and result["ms_per_object"] is None and result["ratio"] is None
    assert "not timed" in capsys.readouterr().out
