"""The Python examples of ``README.md`` and ``docs/*.md`` run as written, on a real YCB-Video
frame of the shared sample root, with only what this machine lacks put in: the sample root for
the full download's path (its frame ``0000/000001`` for ``0048/000001``, a list of that frame
for the download's ``image_sets/train.txt``: the sample root holds a few frames), and the shipped
weights (``.pretrained()``, which each example names as its alternative) for the checkpoints a
training run would have written. The names the examples take as given (``rgb``, ``depth_m``,
``mask``, ``label``, ``K``) are that frame's colour, depth, one object's mask, labels and
intrinsics."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PYTHON = re.compile(r"^```python\n(.*?)^```", re.MULTILINE | re.DOTALL)
FULL_ROOT = "/data/YCB_Video_Dataset"
CHECKPOINT = re.compile(r"\.from_checkpoint\(\"runs/[^\"]+\"\)")


def _snippets() -> dict[str, str]:
    found = {}
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        text = path.read_text(encoding="utf-8")
        for i, code in enumerate(PYTHON.findall(text)):
            found[f"{path.relative_to(ROOT)}#{i}"] = code
    return found


SNIPPETS = _snippets()


def test_the_docs_have_python_examples():
    assert len(SNIPPETS) >= 4, list(SNIPPETS)


@pytest.mark.parametrize("name", sorted(SNIPPETS))
def test_python_example_runs(name: str, ycb_sample_root: Path, capsys, tmp_path: Path):
    from ycb_tools.reader import YCBVideo

    listed = tmp_path / "train.txt"
    listed.write_text("0000/000001\n")
    code = SNIPPETS[name].replace(f"{FULL_ROOT}/image_sets/train.txt", str(listed))
    code = code.replace(FULL_ROOT, str(ycb_sample_root))
    code = code.replace('"0048/000001"', '"0000/000001"')
    code = CHECKPOINT.sub(".pretrained()", code)
    frame = YCBVideo(ycb_sample_root).frame("0000/000001")
    namespace = {
        "rgb": frame.rgb,
        "depth_m": frame.depth,
        "label": frame.label,
        "mask": frame.label == 14,  # the mug
        "K": frame.K,
    }
    exec(compile(code, name, "exec"), namespace)
    printed = capsys.readouterr().out
    if "print(" in code:  # the loops print what the predictors found
        assert printed.strip(), f"{name} printed nothing"
    if "samples" in namespace:
        assert len(namespace["samples"]) > 0
    if "frame" in namespace and name.startswith("docs/data.md"):
        assert np.asarray(namespace["frame"].K).shape == (3, 3)
