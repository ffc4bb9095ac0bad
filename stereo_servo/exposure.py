"""Motion blur: each image integrated over the camera's exposure (``render.exposure_ms``).

A camera's pixel collects light for the whole exposure, so a moving tip is smeared along its
path and its measured centre is that of the path, about half an exposure behind. Here the
image is the trapezoid-weighted average of renders of the arm at the physics sub-steps inside
the exposure that ends at the capture: :class:`QposHistory` keeps the arm's joint positions at
the last sub-steps (pushed by the plant after each one), and :func:`exposed` makes a renderer
class whose every image is that average. The detour through past states touches only
``qpos`` and the kinematics derived from it (:data:`KINEMATICS_FIELDS`), and puts both back
as they were, bit for bit, so the physics and the ground truth go on as if nothing was
rendered (tested).
"""

from __future__ import annotations

from collections import deque

import numpy as np

__all__ = ["QposHistory", "exposure_samples", "exposure_weights", "exposed"]


#: What ``mj_kinematics`` writes: saved before the detour and put back after it.
KINEMATICS_FIELDS = ("xpos", "xquat", "xmat", "xipos", "ximat", "xanchor", "xaxis", "geom_xpos", "geom_xmat",
                     "site_xpos", "site_xmat", "cam_xpos", "cam_xmat", "light_xpos", "light_xdir")


def exposure_samples(exposure_ms: float, physics_dt_s: float) -> int:
    """How many sub-step states an exposure spans, both ends included (1: an instant)."""
    if exposure_ms <= 0:
        return 1
    return int(round(exposure_ms * 1e-3 / physics_dt_s)) + 1


def exposure_weights(n: int) -> np.ndarray:
    """The trapezoid rule's weights for ``n`` equally spaced states, summing to 1."""
    if n <= 1:
        return np.ones(1)
    w = np.ones(n)
    w[0] = w[-1] = 0.5
    return w / w.sum()


class QposHistory:
    """The world's ``qpos`` at the last ``n`` physics sub-steps, oldest first (filled with the
    start state, at rest)."""

    def __init__(self, n: int, qpos: np.ndarray) -> None:
        self._states: deque[np.ndarray] = deque((np.array(qpos, float) for _ in range(int(n))), maxlen=int(n))

    def push(self, qpos: np.ndarray) -> None:
        self._states.append(np.array(qpos, float))

    def reset(self, qpos: np.ndarray) -> None:
        for _ in range(len(self._states)):
            self._states.append(np.array(qpos, float))

    @property
    def states(self) -> list[np.ndarray]:
        return list(self._states)

    def __len__(self) -> int:
        return len(self._states)


def exposed(renderer_class):
    """``renderer_class`` (a :class:`~stereo_servo.render.StereoRenderer`) whose images
    average its renders over the world's :class:`QposHistory` (``world.qpos_history``), with
    :func:`exposure_weights`. Windows render one camera after the other (``parallel`` is off:
    each camera's renders must see the same past states)."""
    import mujoco

    class Exposed(renderer_class):
        def __init__(self, world, **kw) -> None:
            kw["parallel"] = False
            super().__init__(world, **kw)
            self.history: QposHistory = world.qpos_history

        def render_camera(self, name, window=None):
            states = self.history.states
            base = super().render_camera
            if all(np.array_equal(states[0], s) for s in states[1:]):  # at rest: one render is the image
                return base(name, window)
            m, d = self.world.model, self.world.data
            saved = {f: getattr(d, f).copy() for f in ("qpos", *KINEMATICS_FIELDS)}
            acc = None
            try:
                for q, w in zip(states, exposure_weights(len(states))):
                    d.qpos[:] = q
                    mujoco.mj_kinematics(m, d)
                    img = base(name, window).astype(np.float32) * np.float32(w)
                    acc = img if acc is None else acc + img
            finally:  # as it was, bit for bit (after mj_step the kinematics lag qpos by one step)
                for f, v in saved.items():
                    getattr(d, f)[:] = v
            return np.clip(np.rint(acc), 0, 255).astype(np.uint8)

    Exposed.__name__ = Exposed.__qualname__ = f"Exposed{renderer_class.__name__}"
    return Exposed
