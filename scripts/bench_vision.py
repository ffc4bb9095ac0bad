"""Benchmark of the vision pipeline on a rendered stereo pair of a shipped scene (at its resolution).

    python scripts/bench_vision.py [SCENE] [-o docs/results/vision.json]

Writes (and prints) a JSON with its provenance: tip segmentation of both frames per control step (tracked ROI, and a cold
whole-frame search), the t = 0 contour extraction, and a nearest-point query on a
5,000-vertex polyline, timed on SCENE (default circle); then per shipped scene the contour polyline's vertex error against
the true projection (rms, p95, max) and its coverage, and the tip centre's error over 40 arm poses
around the start (rms, median, p95, max), both cameras pooled, at the scene's render settings.
The rms figures are the record behind the error the vision states
(:data:`stereo_servo.vision.STATED_NOISE_PX`).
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


def accuracy() -> dict:
    from stereo_servo.robot import SCENES_DIR
    from stereo_servo.vision import capture_contours

    out = {}
    rng = np.random.default_rng(0)
    for path in sorted(SCENES_DIR.glob("*.toml")):
        scene = load_scene(path)
        world = build_world(scene)
        with StereoRenderer(world) as r:
            images = r.render()
            obs = capture_contours({c.name: im for c, im in zip(scene.rig.cameras, images)},
                                   closed_hint=scene.contour.closed)
            verr, cover = [], []
            for cam in scene.rig.cameras:
                truth = Polyline(cam.project(scene.contour.dense(2e-4)), closed=scene.contour.closed)
                pieces = obs[cam.name].pieces
                verr += [truth.nearest(v).distance for p in pieces for v in p.vertices]
                found = [p.polyline() for p in pieces]
                pts = truth.resampled(spacing=0.5).vertices
                cover.append(np.mean([min(f.nearest(q).distance for f in found) <= 1.0 for q in pts]))
            terr = []
            for _ in range(40):
                world.set_q(scene.initial_q + rng.normal(0.0, 0.02, len(scene.initial_q)))
                for cam, img in zip(scene.rig.cameras, r.render()):
                    o = segment_tip(img)
                    if o.visible and not o.partial:
                        terr.append(float(np.linalg.norm(o.center_px - cam.project(world.tip_position))))
        v, t = np.array(verr), np.array(terr)
        out[path.stem] = {"contour_rms_px": float(np.sqrt(np.mean(v ** 2))),  # vision.STATED_NOISE_PX's record
                          "contour_p95_px": float(np.percentile(v, 95)), "contour_max_px": float(v.max()),
                          "coverage": float(min(cover)), "tip_median_px": float(np.median(t)),
                          "tip_rms_px": float(np.sqrt(np.mean(t ** 2))),
                          "tip_p95_px": float(np.percentile(t, 95)), "tip_max_px": float(t.max()), "tip_n": int(len(t))}
        print(path.stem, out[path.stem], flush=True)
    return out


def timings(name: str) -> dict:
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
    return {"scene": name, "resolution": [int(images[0].shape[1]), int(images[0].shape[0])],
            "tip_tracked_ms": t_tip * 1e3, "tip_cold_ms": t_cold * 1e3, "contour_extraction_ms": t_contour * 1e3,
            "nearest_point_ms": t_nn * 1e3}


def main(argv: list[str] | None = None) -> int:
    import argparse
    from pathlib import Path

    from stereo_servo.provenance import provenance
    from stereo_servo.records import write_json

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene", nargs="?", default="circle")
    ap.add_argument("-o", "--output", type=Path,
                    default=Path(__file__).resolve().parents[1] / "docs" / "results" / "vision.json")
    args = ap.parse_args(argv)
    prov = provenance("python scripts/bench_vision.py " + " ".join(sys.argv[1:] if argv is None else argv))
    t = timings(args.scene)
    print(t, flush=True)
    doc = {"provenance": prov, "timing": t, "accuracy": accuracy()}
    write_json(args.output, doc)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
