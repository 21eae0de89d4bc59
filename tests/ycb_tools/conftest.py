"""Fixtures of the ycb_tools tests: the sample re-written, a damaged copy, the renderer check."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

SAMPLE_FRAMES = ("data/0000/000001", "data/0000/000002", "data_syn/000000")
"""The frames of the YCB-Video sample: two real ones and one synthetic."""


@pytest.fixture(scope="session")
def renderer_available() -> None:
    """Skips (with the renderer's reason) where no off-screen OpenGL renderer runs."""
    render = pytest.importorskip("ycb_tools.render")
    try:
        render.Renderer(32, 32).release()
    except render.RendererUnavailable as e:
        pytest.skip(str(e))


@pytest.fixture(scope="session")
def written_root(ycb_sample_root: Path, tmp_path_factory) -> Path:
    """The sample frames read and written again by the project's writer, with the models."""
    from ycb_tools.reader import YCBVideo
    from ycb_tools.writer import write_frame

    root = tmp_path_factory.mktemp("written")
    source = YCBVideo(ycb_sample_root)
    for name in SAMPLE_FRAMES:
        write_frame(root, source.frame(name))
    shutil.copytree(ycb_sample_root / "models", root / "models")
    return root


@pytest.fixture(scope="session")
def broken_root(written_root: Path, tmp_path_factory) -> Path:
    """A copy of ``written_root`` with four damaged files: a truncated depth PNG, a missing
    colour PNG, a label that is no PNG and an unreadable ``points.xyz``."""
    root = tmp_path_factory.mktemp("broken") / "root"
    shutil.copytree(written_root, root)
    (root / "data" / "0000" / "000001-depth.png").write_bytes(b"\x89PNG\r\n\x1a\nxx")
    (root / "data" / "0000" / "000001-color.png").unlink()
    (root / "data_syn" / "000000-label.png").write_bytes(b"junk")
    (root / "models" / "009_gelatin_box" / "points.xyz").write_text("oops\n")
    return root


@pytest.fixture(scope="session")
def broken_list(broken_root: Path) -> Path:
    """A list file of the frames of ``broken_root`` and one frame it does not have."""
    listing = broken_root.parent / "list.txt"
    listing.write_text("0000/000001\n0000/000002\ndata_syn/000000\n0000/000099\n")
    return listing


@pytest.fixture
def flat_mesh_folder(tmp_path: Path) -> Path:
    """A folder holding one mesh without volume: a flat 10 cm square, ``sheet.stl``."""
    import trimesh

    flat = trimesh.Trimesh(
        [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]], [[0, 1, 2], [1, 3, 2]]
    )
    folder = tmp_path / "flat"
    folder.mkdir()
    flat.export(folder / "sheet.stl")
    return folder
