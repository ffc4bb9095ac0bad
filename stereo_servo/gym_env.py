"""A Gymnasium environment: drive the tip yourself, seen through the scene's two cameras.

Importing this module registers ``stereo_servo/StereoServo-v0``::

    import gymnasium
    import stereo_servo.gym_env  # registers the environment (needs the ``viewer`` extra)
    from stereo_servo.policies import ChangPolicy

    env = gymnasium.make("stereo_servo/StereoServo-v0", scene="circle", observation="features")
    obs, info = env.reset(seed=0)
    policy = ChangPolicy(env.unwrapped.scene)
    policy.reset(obs, info)
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs, info))
        if terminated or truncated:
            break
    print(info["status"], env.unwrapped.metrics()["following_error_mm"])

The environment runs the episode's own stages (:func:`stereo_servo.stages.build_stages`:
the rendered cameras, the vision, the arm's differential IK, servos and physics) through the
episode's own step machine (:class:`stereo_servo.loop.StepLoop`); the policy stands where the
controller stands in :func:`stereo_servo.run_episode`. One :meth:`~StereoServoEnv.step` is one
control step (1/``episode.control_rate_hz``).

**Action**: the tip's Cartesian velocity u [m/s] in the robot's base frame, a ``Box(3)`` of
±v_max (``controller.v_max_mm_s``) per component; an action outside it is clipped to it
(``info["action_clipped"]``), a non-finite one is a ``ValueError``. While the tip is unseen in an
image the action is not applied: the arm holds (``episode.unseen_tip = "hold"``) or coasts on
the last applied action (``"coast"``), as in an episode.

**Observation** (``observation=``):

- ``"features"``, a ``Dict``: ``tip_px`` (4,) the measured tip [u1, v1, u2, v2] [px] (0 where
  unseen); ``visible`` (2,) 0/1 per image; ``nearest_px`` (4,) the point of each image's contour
  nearest to the measured tip [px] (the paper's y_di, eq. 3-4; 0 where unseen); ``falsified``
  (2,) per image the share of the contour's image that the paper's falsifier (eq. 5-6, with ε)
  has removed: the tip's images came within ε of it in both images at once.
- ``"pixels"``: both cameras' whole images, ``(2, H, W, 3)`` uint8 at ``pixels_scale`` × the
  camera resolution.

**Reward**, per step: the arc length of the true contour C newly covered [mm] (a bin of C, at
most 1 mm long, counts once the tip has come within 0.5 mm of it, as ``coverage`` in the
metrics) minus the true tip's distance to C [mm] times the step [s]. It uses the ground truth:
a policy sees only its observation.

**Termination**: ``terminated`` with ``info["status"]`` ``"completed"`` once the tip has
covered ``COMPLETED_COVERAGE`` of C within 0.5 mm (ground truth: the simulator's judgement,
never a policy's claim), or on a failure of the episode: ``tip_lost`` (unseen longer than
``episode.tip_lost_timeout_s``), ``ik_failure``, ``error`` (the physics). ``truncated`` at
``episode.duration_s`` (``"timeout"``). After the end, :meth:`~StereoServoEnv.metrics` gives the
episode's ``metrics.json`` figures (:func:`stereo_servo.episode.finish`: the same function as
``run_episode``).

**Seeding**: ``reset(seed=s)`` seeds the sensor's pixel noise (``vision.noise_sigma``) with s;
the first reset without a seed uses the scene's ``episode.seed`` (so a policy that is Chang's
controller reproduces :func:`~stereo_servo.run_episode` bit for bit), later ones draw from the
environment's generator.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from .errors import StereoServoError
from .loop import LoopEnd, PhaseTimer, StepLoop
from .scene import Scene, load_scene
from .stages import Stages, build_stages, episode_steps
from .status import Status

__all__ = ["StereoServoEnv", "ENV_ID", "COMPLETED_COVERAGE", "COVERED_WITHIN_M"]

#: The registered id.
ENV_ID = "stereo_servo/StereoServo-v0"
#: The share of C covered within :data:`COVERED_WITHIN_M` that ends an episode ``completed``.
COMPLETED_COVERAGE = 0.99
#: A bin of C is covered once the true tip came this close [m] (the project's accuracy goal).
COVERED_WITHIN_M = 0.5e-3
_BIN_M = 1e-3  # the coverage bins' length at most [m] (as stereo_servo.metrics.coverage)


class _Coverage:
    """Bins of C covered within ``within_m`` by the tip's samples, as
    :func:`stereo_servo.metrics.coverage` counts them, one sample at a time."""

    def __init__(self, contour, within_m: float) -> None:
        self.contour, self.within = contour, within_m
        self.L = contour.length
        self.n = max(int(np.ceil(self.L / _BIN_M)), 1)
        self.hit = np.zeros(self.n, dtype=bool)
        self._prev: float | None = None  # the last sample's arc length, if it was within

    def _index(self, x: float) -> int:
        return int(np.floor(x / self.L * self.n + 1e-9))

    def add(self, tip: np.ndarray) -> tuple[float, float]:
        """Add the true tip [m]; returns (newly covered arc length [m], distance to C [m])."""
        s_arr, d_arr = self.contour.nearest(np.asarray(tip, float)[None])
        s, d = float(s_arr[0]), float(d_arr[0])
        before = int(self.hit.sum())
        if d < self.within:
            self.hit[min(self._index(s), self.n - 1) % self.n] = True
            if self._prev is not None:
                a, b = self._prev, s
                if self.contour.closed and abs(b - a) > self.L / 2:  # across the seam
                    a, b = (a, b + self.L) if b < a else (a + self.L, b)
                lo, hi = sorted((a, b))
                ks = np.arange(self._index(lo), self._index(hi) + 1)
                self.hit[ks % self.n if self.contour.closed else np.minimum(ks, self.n - 1)] = True
            self._prev = s
        else:
            self._prev = None
        return (int(self.hit.sum()) - before) * self.L / self.n, d

    @property
    def fraction(self) -> float:
        return float(self.hit.mean())


class _Action:
    """A policy's action as the loop's command (the log reads ``info`` by key)."""

    def __init__(self, u: np.ndarray, status: Status, info: dict[str, Any]) -> None:
        self.u, self.status, self.info = u, status, info


class StereoServoEnv(gymnasium.Env):
    """The scene's episode as a Gymnasium environment (see the module's description).

    Args:
        scene: a shipped scene's name, a scene file, or a :class:`~stereo_servo.scene.Scene`.
        observation: ``"features"`` or ``"pixels"``.
        overrides: ``KEY=VALUE`` scene overrides (with a name or a path).
        pixels_scale: the pixel observation's size relative to the cameras' resolution, in (0, 1].
        render_mode: ``"rgb_array"``: :meth:`render` returns both views side by side.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, scene: str | Path | Scene = "circle", observation: str = "features",
                 overrides: list[str] | dict[str, Any] | None = None, pixels_scale: float = 0.25,
                 render_mode: str | None = None) -> None:
        if observation not in ("features", "pixels"):
            raise ValueError(f"observation must be 'features' or 'pixels', got {observation!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if not (isinstance(pixels_scale, (int, float)) and 0 < pixels_scale <= 1):
            raise ValueError(f"pixels_scale must be in (0, 1], got {pixels_scale!r}")
        if isinstance(scene, Scene):
            if overrides:
                raise StereoServoError("overrides apply to a scene path or name; load_scene(path, overrides) first")
            self.scene = scene
        else:
            self.scene = load_scene(scene, overrides)
        self.observation, self.render_mode, self.pixels_scale = observation, render_mode, float(pixels_scale)
        ep = self.scene.config.episode
        self.dt = 1.0 / ep.control_rate_hz
        self.metadata = {**self.metadata, "render_fps": ep.control_rate_hz}
        self.v_max = float(self.scene.settings["controller"]["v_max_mm_s"]) * 1e-3
        self.epsilon_px = float(self.scene.epsilon_px)
        self.action_space = spaces.Box(-self.v_max, self.v_max, shape=(3,), dtype=np.float64)
        W, H = self.scene.resolution
        hi = np.array([W, H, W, H], dtype=np.float64)
        from .video import video_shape

        self._view_size = video_shape(self.scene.resolution, self.pixels_scale)
        if observation == "features":
            self.observation_space = spaces.Dict({
                "tip_px": spaces.Box(0.0, hi, dtype=np.float64),
                "visible": spaces.MultiBinary(2),
                "nearest_px": spaces.Box(0.0, hi, dtype=np.float64),
                "falsified": spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float64),
            })
        else:
            w, h = self._view_size
            self.observation_space = spaces.Box(0, 255, shape=(2, h, w, 3), dtype=np.uint8)
        self.stages: Stages | None = None
        self._loop: StepLoop | None = None
        self._views = None
        self._end: LoopEnd | None = None
        self._resets = 0

    # -- the episode ---------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._close_stages()
        if seed is not None:
            sensor_seed = int(seed)
        elif self._resets == 0:
            sensor_seed = int(self.scene.config.episode.seed)
        else:
            sensor_seed = int(self.np_random.integers(2**31))
        self._resets += 1
        self.stages = build_stages(self.scene, controller=_NoController(), seed=sensor_seed)
        ep = self.scene.config.episode
        self._steps = episode_steps(self.scene)
        self._timer = PhaseTimer(self._steps + 1)
        self._loop = StepLoop(self.stages.sensor, self.stages.plant, steps=self._steps, dt=self.dt,
                              on_step=self.stages.recorder, stop_when=lambda status: False,
                              tip_lost_timeout_s=ep.tip_lost_timeout_s, unseen=ep.unseen_tip, timer=self._timer)
        self._wall0 = time.perf_counter()
        self._end = None
        self._coverage = _Coverage(self.scene.contour, COVERED_WITHIN_M)
        self._following = False
        m = self._loop.observe()
        from .controllers.chang.falsifier import Falsifier

        self._falsifier = Falsifier(self._loop.contours)
        _, dist = self._coverage.add(self._loop.plant.tip_position)
        self._seen(m)
        info = self._info(m, reward_parts=(0.0, dist))
        info["contours"] = self._loop.contours  # the t = 0 contour images (a controller policy starts on them)
        return self._observation(m), info

    def step(self, action):
        if self._loop is None:
            raise StereoServoError("call reset() before step()")
        if self._end is not None:
            raise StereoServoError(f"the episode ended ({self._end.status}); call reset()")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise ValueError(f"the action must be 3 finite tip velocities [m/s], got {action!r}")
        clipped = bool(np.any(np.abs(a) > self.v_max))
        a = np.clip(a, -self.v_max, self.v_max)
        m = self._m
        cmd = None
        if m.seen:
            status = Status.FOLLOWING if self._following else Status.APPROACHING
            cmd = _Action(a, status, {"yd": self._near.copy(), "e": m.y - self._near})
        try:
            end = self._loop.act(cmd)
        except KeyboardInterrupt:
            end = self._loop.fail("interrupted")
        except Exception as exc:  # noqa: BLE001 - the episode ends "error" and keeps its log
            end = self._loop.fail("error", exc)
        terminated = truncated = False
        if end is not None:  # the step was recorded; the plant did not move
            self._end = end
            truncated = end.status == "timeout"
            terminated = not truncated
            progress, dist = 0.0, float(self.scene.contour.distance(self._loop.plant.tip_position))
        else:
            try:
                self._seen(self._loop.observe())
            except Exception as exc:  # noqa: BLE001
                self._end = self._loop.fail("error", exc)
                terminated = True
            progress, dist = self._coverage.add(self._loop.plant.tip_position)
            if not terminated and self._coverage.fraction >= COMPLETED_COVERAGE:
                self._end = LoopEnd("completed", self._loop.n_done, self._loop.last_command)
                terminated = True
        reward = progress * 1e3 - dist * 1e3 * self.dt
        info = self._info(self._m, reward_parts=(progress, dist))
        info["action_clipped"] = clipped
        return self._observation(self._m), float(reward), terminated, truncated, info

    def _seen(self, m) -> None:
        """Take a new measurement: per image the contour point nearest to the tip (the paper's
        y_di; zeros where unseen), and the paper's falsifier (eq. 6): the tip within ε in both
        images removes I_1 × I_2 from M."""
        self._m = m
        self._near = np.zeros(4)
        hits = []
        for i, c in enumerate(self._loop.contours):
            if m.visible[i]:
                n = c.nearest(m.y[2 * i:2 * i + 2])
                self._near[2 * i:2 * i + 2] = n.point
                hits.append(c.interval_within(m.y[2 * i:2 * i + 2], self.epsilon_px, n.s)
                            if n.distance < self.epsilon_px else None)
            else:
                hits.append(None)
        if all(iv is not None for iv in hits):
            self._following = True
            self._falsifier.falsify(hits[0], hits[1], extend_chain=False)

    def _observation(self, m):
        if self.observation == "pixels":
            return self._pixels()
        W, H = self.scene.resolution
        hi = np.array([W, H, W, H], dtype=np.float64)
        vis = np.asarray(m.visible, bool)
        y = np.where(np.repeat(vis, 2), m.y, 0.0)
        return {"tip_px": np.clip(y, 0.0, hi), "visible": vis.astype(np.int8),
                "nearest_px": np.clip(self._near, 0.0, hi),
                "falsified": np.clip(np.asarray(self._falsifier.visited_fraction(), float), 0.0, 1.0)}

    def _pixels(self) -> np.ndarray:
        if self._views is None:
            from .video import ViewRenderer

            self._views = ViewRenderer(self.stages.world, self.pixels_scale)
        return np.stack(self._views.render(self.stages.world.data.qpos))

    def _info(self, m, reward_parts: tuple[float, float]) -> dict[str, Any]:
        """What a policy that is a controller needs (the t = 0 contour images, the exact
        measurement and time) and the ground truth the reward was made of."""
        progress, dist = reward_parts
        return {
            "t": self._loop.t, "step": self._loop.n_done, "y": np.array(m.y, float),
            "visible": np.array(m.visible, bool),
            "arm_tip": None if m.arm_tip is None else np.array(m.arm_tip, float),  # the arm's FK tip [m]
            "measurement_noise_px": getattr(self.stages.sensor, "measurement_noise_px", None),
            "status": self._end.status if self._end is not None else "running",
            "coverage": self._coverage.fraction, "distance_mm": dist * 1e3, "progress_mm": progress * 1e3,
        }

    def metrics(self, controller=None) -> dict[str, Any]:
        """The episode's metrics (as ``metrics.json``), after it ended (or up to now);
        ``controller``: the policy's controller, whose own figures (the verdict's) join them."""
        return self.result(controller).metrics

    def result(self, controller=None):
        """The episode's :class:`~stereo_servo.episode.EpisodeResult` (log and metrics), its
        status ``running`` before the end; ``controller`` as :meth:`metrics`."""
        from dataclasses import replace

        from .episode import finish

        if self.stages is None:
            raise StereoServoError("call reset() first: no episode has run")
        end = self._end if self._end is not None else LoopEnd("running", self._loop.n_done, self._loop.last_command)
        stages = self.stages if controller is None else replace(self.stages, controller=controller)
        return finish(stages, end, self._timer, time.perf_counter() - self._wall0)

    # -- rendering and closing -----------------------------------------------------------------

    def render(self):
        if self.render_mode != "rgb_array" or self.stages is None:
            return None
        return np.concatenate(self._pixels(), axis=1)

    def _close_stages(self) -> None:
        if self._views is not None:
            self._views.close()
            self._views = None
        if self.stages is not None:
            self.stages.sensor.close()
            self.stages.recorder.close()
            self.stages = None
        self._loop = None

    def close(self) -> None:
        self._close_stages()
        super().close()


class _NoController:
    """The environment's stages have no controller: the policy acts."""

    def start(self, contours) -> None:  # pragma: no cover - never called
        raise StereoServoError("the environment's policy acts; its stages run no controller")

    def step(self, y, t):  # pragma: no cover - never called
        raise StereoServoError("the environment's policy acts; its stages run no controller")


if ENV_ID not in gymnasium.envs.registry:
    gymnasium.register(id=ENV_ID, entry_point="stereo_servo.gym_env:StereoServoEnv")
