"""The vision and the controller timed alone, on inputs recorded from one rendered episode.

    python scripts/bench_replay.py [SCENE] [--steps N] [--repeats R] [-o JSON]

One rendered episode of SCENE (video off, its first N control steps) records what the loop gave
the two stages that are not rendering: every tip window each camera's tracker measured (with the
tracker's state before it), and the controller's t = 0 contour images, every measurement it was
stepped with and every command it answered. Then, in the same process and with nothing else
running in it:

- the tip: each recorded window measured again by a fresh tracker in the recorded state, best
  of R passes; per window and per control step (both tips);
- the controller: a fresh controller started on the recorded contours and stepped with the
  recorded measurements, best of R passes per step; its commands must equal the episode's to
  the bit (else the script fails: the replay would not be the same work);

next to the episode's own per-step medians of the same phases (``timing_ms``). The ratio says
how much slower the two run inside the loop than alone (the renderer between them goes through
the caches; the loop's vision phase also holds the readout's bookkeeping). Times are this
machine's, with its load: compare figures of one run.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("STEREO_SERVO_NO_VIDEO", "1")

import numpy as np

from stereo_servo.controllers import build_controller
from stereo_servo.episode import run
from stereo_servo.stages import build_stages
from stereo_servo.records import write_json
from stereo_servo.scene import load_scene
from stereo_servo.tip import TipTracker

class SpyController:
    """The episode's controller, recording its t = 0 contour images, every measurement it is
    stepped with and every command it answers (into ``rec``)."""

    def __init__(self, inner, rec: dict) -> None:
        self.inner, self.rec = inner, rec

    @property
    def measurement_noise_px(self):
        return getattr(self.inner, "measurement_noise_px", None)

    @measurement_noise_px.setter
    def measurement_noise_px(self, value) -> None:
        if hasattr(self.inner, "measurement_noise_px"):
            self.inner.measurement_noise_px = value

    def start(self, contours):
        self.rec["contours"] = contours
        self.rec["noise_px"] = self.measurement_noise_px
        return self.inner.start(contours)

    def step(self, y, t):
        self.rec["steps"].append((np.array(y, float), float(t)))
        out = self.inner.step(y, t)
        self.rec["u"].append(np.array(out.u, float))
        return out

    def __getattr__(self, name):  # the verdict's figures (metrics) are the inner controller's
        return getattr(self.inner, name)


def recording_stages(scene, rec: dict):
    """The scene's stages with the controller wrapped in a :class:`SpyController` and each
    tracker's window measurements recorded (with the tracker's state before each)."""
    stages = build_stages(scene)
    for tracker in stages.sensor.trackers:
        def spy_window(image, origin, resolution, _tr=tracker, _update=tracker.update_window):
            last = None if _tr.last_center_px is None else _tr.last_center_px.copy()
            rec["windows"].append((image.copy(), tuple(origin), tuple(resolution), last, _tr.last_radius_px, _tr.camera))
            return _update(image, origin, resolution)

        tracker.update_window = spy_window
    return replace(stages, controller=SpyController(stages.controller, rec))


def replay_tips(windows) -> float:
    """One pass over the recorded windows [s]."""
    t0 = time.perf_counter()
    for image, origin, resolution, last, radius, camera in windows:
        tr = TipTracker(camera=camera)
        tr.last_center_px, tr.last_radius_px = last, radius
        tr.update_window(image, origin, resolution)
    return time.perf_counter() - t0


def replay_controller(scene, rec: dict) -> tuple[np.ndarray, np.ndarray]:
    """One pass of a fresh controller over the recorded measurements: per-step times [s] and
    its commands."""
    c = build_controller(scene)
    if hasattr(c, "measurement_noise_px"):
        c.measurement_noise_px = rec["noise_px"]
    c.start(rec["contours"])
    times, us = [], []
    for y, t in rec["steps"]:
        t0 = time.perf_counter()
        out = c.step(y, t)
        times.append(time.perf_counter() - t0)
        us.append(np.array(out.u, float))
    return np.asarray(times), np.asarray(us)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene", nargs="?", default="circle")
    ap.add_argument("--steps", type=int, default=400, help="control steps of the recorded episode (default 400)")
    ap.add_argument("--repeats", type=int, default=5, help="passes over the recordings; the best counts (default 5)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scene override")
    ap.add_argument("-o", "--output", type=Path, help="write the figures as JSON")
    args = ap.parse_args(argv)

    scene = load_scene(args.scene, args.set)
    rec: dict = {"windows": [], "steps": [], "u": []}
    res = run(recording_stages(scene, rec), out_dir=None, video=False, figure=False, max_steps=args.steps)
    if res.status == "error":
        print(f"the recorded episode failed: {res.metrics.get('error')}", file=sys.stderr)
        return 1
    if not rec["windows"] or not rec["steps"]:
        print(f"nothing to replay: {len(rec['windows'])} windows, {len(rec['steps'])} controller steps "
              "(render.roi = false reads no windows)", file=sys.stderr)
        return 1
    steps = len(rec["steps"])
    tip_s = min(replay_tips(rec["windows"]) for _ in range(args.repeats))
    best = None
    for _ in range(args.repeats):
        times, us = replay_controller(scene, rec)
        if not np.array_equal(us, np.asarray(rec["u"])):
            print("the replayed controller's commands differ from the episode's: not the same work", file=sys.stderr)
            return 1
        best = times if best is None else np.minimum(best, times)
    windows_per_step = len(rec["windows"]) / steps
    loop = res.metrics["timing_ms"]
    out = {
        "command": "python scripts/bench_replay.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "scene": scene.name,
        "resolution": list(scene.resolution),
        "episode": {"status": res.status, "steps": res.metrics["steps"], "vision_ms_median": loop["vision"],
                    "control_ms_median": loop["control"]},
        "tip": {"windows": len(rec["windows"]), "ms_per_window": 1e3 * tip_s / len(rec["windows"]),
                "ms_per_step": 1e3 * tip_s / steps, "windows_per_step": windows_per_step},
        "controller": {"steps": steps, "ms_median": float(1e3 * np.median(best)), "ms_mean": float(1e3 * best.mean()),
                       "ms_p90": float(1e3 * np.percentile(best, 90)), "same_commands": True},
        "repeats": args.repeats,
        "load_average": list(os.getloadavg()),
    }
    out["in_loop_vs_alone"] = {"vision": loop["vision"] / out["tip"]["ms_per_step"],
                               "control": loop["control"] / out["controller"]["ms_median"]}
    print(f"{scene.name} at {scene.resolution[0]}×{scene.resolution[1]}, {steps} steps of a `{res.status}` episode:")
    print(f"  tip, alone:        {out['tip']['ms_per_window']:.3f} ms a window, {out['tip']['ms_per_step']:.3f} ms a step "
          f"({windows_per_step:.2f} windows a step); in the loop {loop['vision']:.3f} ms "
          f"({out['in_loop_vs_alone']['vision']:.2f}×)")
    print(f"  controller, alone: median {out['controller']['ms_median']:.3f} ms, mean {out['controller']['ms_mean']:.3f}, "
          f"p90 {out['controller']['ms_p90']:.3f} (the same commands); in the loop {loop['control']:.3f} ms "
          f"({out['in_loop_vs_alone']['control']:.2f}×)")
    if args.output:
        write_json(args.output, out)
        print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
