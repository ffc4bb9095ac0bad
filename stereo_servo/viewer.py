"""An episode watched in MuJoCo's own viewer (``stereo-servo view SCENE``).

The episode's stages (:func:`stereo_servo.stages.build_stages`) run as in ``run``; after each
control step the passive viewer (``mujoco.viewer.launch_passive``) is synced with the
simulation and the loop waits, where it is ahead, until the wall clock has caught up with
the simulation clock. The viewer only reads the simulation's state, so the episode's log and
metrics are those of ``run`` with the same scene. Closing the window ends the episode
``interrupted`` (with its log kept, as Ctrl-C does).

A viewer needs a display: without one (no ``DISPLAY`` or ``WAYLAND_DISPLAY``)
:func:`view_episode` raises :class:`NoDisplayError` before any simulation; watch the
episode's video or its Rerun recording (``stereo-servo run SCENE --rerun PATH.rrd``) instead.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from typing import TYPE_CHECKING

from .errors import StereoServoError

if TYPE_CHECKING:
    from .scene import Scene

__all__ = ["NoDisplayError", "has_display", "view_episode"]


class NoDisplayError(StereoServoError):
    """There is no display for MuJoCo's viewer window."""


def has_display() -> bool:
    """Whether a window can open: an X11 ``DISPLAY`` or a ``WAYLAND_DISPLAY`` is set."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class _Pacer:
    """The per-step hook: sync the viewer, then sleep until the wall clock reaches the step's
    simulation time; a closed window ends the episode (KeyboardInterrupt, as Ctrl-C)."""

    def __init__(self, handle, realtime: bool) -> None:
        self.handle, self.realtime = handle, realtime
        self.wall0: float | None = None
        self.behind_steps = 0  # steps the episode ran slower than the simulation clock

    def __call__(self, record) -> None:
        if not self.handle.is_running():
            raise KeyboardInterrupt  # the window was closed
        self.handle.sync()
        now = time.perf_counter()
        if self.wall0 is None:
            self.wall0 = now - record.t
        wait = self.wall0 + record.t - now
        if wait > 0 and self.realtime:
            time.sleep(wait)
        elif wait < 0:
            self.behind_steps += 1


def view_episode(scene: "Scene", *, out_dir: str | Path | None = None, realtime: bool = True,
                 screenshot: str | Path | None = None, keep_open_s: float = 0.0):
    """Run the scene's episode in MuJoCo's passive viewer and return its
    :class:`~stereo_servo.episode.EpisodeResult` (``metrics["viewer"]`` says how many steps ran
    behind the simulation clock).

    Args:
        scene: a :class:`~stereo_servo.scene.Scene`.
        out_dir: write ``metrics.json``, ``log.npz`` and ``figure.png`` there (no video).
        realtime: hold the episode to the simulation clock (False: as fast as it runs).
        screenshot: save a PNG of the display (the viewer's window) at the end (X11).
        keep_open_s: keep the window open this long after the end [s].
    """
    if not has_display():
        raise NoDisplayError("view needs a display for MuJoCo's viewer and this session has none (no DISPLAY or "
                             "WAYLAND_DISPLAY); watch the episode's video (stereo-servo run SCENE) or its Rerun "
                             "recording (stereo-servo run SCENE --rerun PATH.rrd) instead")
    import warnings

    import mujoco
    import mujoco.viewer

    # the viewer's thread tears GLFW down before its window's last callbacks: harmless, not the user's
    warnings.filterwarnings("ignore", message=".*GLFW library is not initialized.*")

    from .episode import run
    from .records import OutputDir
    from .stages import build_stages

    if out_dir is not None:
        OutputDir(Path(out_dir)).check()
    if screenshot is not None:
        shot = Path(screenshot)
        if shot.suffix.lower() != ".png":
            raise StereoServoError(f"--screenshot {shot}: the file name must end in .png")
        OutputDir(shot.parent if str(shot.parent) else Path(".")).check()
    stages = build_stages(scene)
    model, data = stages.world.model, stages.world.data
    with mujoco.viewer.launch_passive(model, data, show_left_ui=False, show_right_ui=False) as handle:
        with handle.lock():  # look at the contour from the cameras' side, the arm in view
            handle.cam.lookat[:] = scene.contour.dense(5e-3).mean(axis=0)
            handle.cam.distance = 1.6
            handle.cam.azimuth, handle.cam.elevation = 200.0, -25.0
        pacer = _Pacer(handle, realtime)
        stages.recorder.watchers.append(pacer)
        result = run(stages, out_dir=out_dir, video=False, figure=out_dir is not None,
                     extra_metrics=lambda: {"viewer": {"behind_steps": pacer.behind_steps, "realtime": realtime}})
        if handle.is_running():
            handle.sync()
            time.sleep(0.3)  # let the viewer's thread draw the last state
            if screenshot is not None:
                _grab(Path(screenshot))
            end = time.perf_counter() + max(0.0, keep_open_s)
            while handle.is_running() and time.perf_counter() < end:
                time.sleep(0.05)
    return result


def _grab(path: Path) -> None:
    """A PNG of the X display (the viewer's window on it)."""
    from PIL import ImageGrab

    try:
        image = ImageGrab.grab(xdisplay=os.environ.get("DISPLAY"))
    except OSError as exc:
        raise StereoServoError(f"--screenshot: the display could not be read ({exc}); X11 only") from None
    image.save(path)
