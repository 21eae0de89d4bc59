"""Milliseconds per off-screen render (colour + depth + label) of a ~150k-face YCB scene.

Usage: python benchmarks/bench_render.py [--objects N] [--renders N] [--json OUT]

The scene: N YCB-Video meshes (16,384 faces each) at random poses 0.6-1.1 m in front of the
YCB-Video camera, on a table plane that fills the image behind them; 640x480. Reported:
the mean over --renders renders after two warm-up renders, with and without the table, with
back-face culling of the closed meshes switched off for comparison, and ``visible_alone`` of
the first 5 objects.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
from common import emit
from scipy.spatial.transform import Rotation

from ycb_tools import registry
from ycb_tools.meshes import load_model_mesh
from ycb_tools.render import Renderer, is_closed_outward

TABLE = 1000  # mesh key of the table plane


def _mean_ms(fn, repeats: int) -> float:
    fn()
    fn()
    t0 = time.perf_counter()
    for _ in range(repeats):
        fn()
    return 1000 * (time.perf_counter() - t0) / repeats


def _scene(renderer: Renderer, n_objects: int, seed: int, cull: bool | None):
    """Upload meshes under keys 1..n (and the table) and return (items, faces, closed)."""
    rng = np.random.default_rng(seed)
    items, faces, closed = [], 0, 0
    for key, name in enumerate(registry.CLASS_NAMES[:n_objects], start=1):
        mesh = load_model_mesh(name)
        colors = np.clip(
            rng.uniform(0.2, 0.9, 3) + 0.05 * rng.standard_normal((len(mesh.vertices), 3)), 0, 1
        )
        renderer.add_mesh(key, mesh.vertices, mesh.faces, colors, cull_back_faces=cull)
        pose = np.eye(4)
        pose[:3, :3] = Rotation.random(random_state=seed + key).as_matrix()
        pose[:3, 3] = rng.uniform([-0.2, -0.12, 0.6], [0.2, 0.12, 1.1])
        items.append((key, pose, key))
        faces += len(mesh.faces)
        closed += is_closed_outward(mesh.vertices, mesh.faces)
    # a 4 m square tilted 60 degrees away from the camera, 1.3 m deep at the image centre
    corners = np.array([[-2.0, -2.0, 0.0], [2.0, -2.0, 0.0], [2.0, 2.0, 0.0], [-2.0, 2.0, 0.0]])
    renderer.add_mesh(
        TABLE, corners, np.array([[0, 1, 2], [0, 2, 3]]), rng.uniform(0.3, 0.6, (4, 3))
    )
    table = np.eye(4)
    table[:3, :3] = Rotation.from_euler("x", -60, degrees=True).as_matrix()
    table[:3, 3] = [0.0, 0.0, 1.3]
    return items, (TABLE, table, 0), faces, closed


def run(objects: int = 9, renders: int = 20, seed: int = 0) -> dict:
    """Time the scene of ``objects`` meshes (see the module docstring), ``renders`` renders a
    figure. Returns milliseconds per render (``render_ms``, ``render_ms_without_table``,
    ``render_ms_without_culling``, ``visible_alone_ms_5_objects``) and scene facts.

    Raises:
        ycb_tools.render.RendererUnavailable: no OpenGL (EGL) context can be made.
    """
    K = registry.DEFAULT_CAMERA.K
    light = np.array([0.3, -0.5, -1.0])
    with Renderer(640, 480) as renderer:
        items, table, faces, closed = _scene(renderer, objects, seed, cull=None)
        scene = [table, *items]
        out = renderer.render(K, scene, light_dir=light)
        render_ms = _mean_ms(lambda: renderer.render(K, scene, light_dir=light), renders)
        objects_ms = _mean_ms(lambda: renderer.render(K, items, light_dir=light), renders)
        alone_ms = _mean_ms(lambda: renderer.visible_alone(K, items[:5]), renders)
        alone = renderer.visible_alone(K, items[:5])
        visible = [int((out.label == key).sum()) for key, _, _ in items[:5]]

    with Renderer(640, 480) as renderer:
        items, table, _, _ = _scene(renderer, objects, seed, cull=False)
        scene = [table, *items]
        no_cull_ms = _mean_ms(lambda: renderer.render(K, scene, light_dir=light), renders)

    return {
        "benchmark": "offscreen_render_ms_640x480",
        "render_ms": render_ms,
        "render_ms_without_table": objects_ms,
        "render_ms_without_culling": no_cull_ms,
        "visible_alone_ms_5_objects": alone_ms,
        "faces": faces + 2,
        "objects": objects,
        "closed_objects_culled": int(closed),
        "renders": renders,
        "visible_fraction_first_5": [
            round(v / a, 3) if a else None for v, a in zip(visible, alone, strict=True)
        ],
        "image_coverage": float((out.depth > 0).mean()),
        "lp_num_threads": os.environ.get("LP_NUM_THREADS", "default"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=9)
    parser.add_argument("--renders", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    emit(run(args.objects, args.renders, args.seed), args.json)


if __name__ == "__main__":
    main()
