"""Benchmark of the vision pipeline on a rendered 640×480 stereo pair of a shipped scene.

    python scripts/bench_vision.py [SCENE]

Prints: tip segmentation of both frames per control step (tracked ROI, and a cold
whole-frame search), the t = 0 contour extraction, and a nearest-point query on a
5,000-vertex polyline.
"""
from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from stereo_servo.polyline import Polyline
from stereo_servo.render import StereoRenderer
from stereo_servo.scene import load_scene
from stereo_servo.vision import TipTracker, extract_contour, segment_tip
from stereo_servo.world import build_world


def per_call(fn, n: int) -> float:
    fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def main() -> None:
    name = sys.argv[1] if len(sys.argv) > 1 else "circle"
    scene = load_scene(name)
    world = build_world(scene)
    with StereoRenderer(world) as r:
        images = r.render()
    trackers = [TipTracker(camera=c.name) for c in scene.rig.cameras]

    def step() -> None:
        for tr, img in zip(trackers, images):
            tr.update(img)

    t_tip = per_call(step, 2000)
    t_cold = per_call(lambda: [segment_tip(img) for img in images], 200)
    t_contour = per_call(lambda: [extract_contour(img, closed_hint=scene.contour.closed) for img in images], 5)
    th = np.linspace(0, 2 * np.pi, 5000, endpoint=False)
    pl = Polyline(np.column_stack([320 + 200 * np.cos(th), 240 + 150 * np.sin(3 * th) * np.cos(th)]), closed=True)
    rng = np.random.default_rng(0)
    qs = rng.uniform([0, 0], [640, 480], size=(2000, 2))
    it = iter(np.tile(qs, (3, 1)))
    t_nn = per_call(lambda: pl.nearest(next(it)), 2000)
    print(f"scene {name}, {images[0].shape[1]}x{images[0].shape[0]}, {os.cpu_count()} CPUs")
    print(f"tip, both frames per control step (tracked ROI): {t_tip * 1e3:.3f} ms")
    print(f"tip, both frames, cold whole-frame search:      {t_cold * 1e3:.3f} ms")
    print(f"contour extraction at t = 0, both frames:        {t_contour * 1e3:.1f} ms")
    print(f"nearest point on a 5,000-vertex polyline:        {t_nn * 1e3:.4f} ms")


if __name__ == "__main__":
    main()
