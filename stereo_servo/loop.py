"""One control loop over three stages: a :class:`Sensor`, a :class:`Controller`, a :class:`Plant`.

Per step k (t = k·dt)::

    frames = sensor.acquire()                    # render (or project)      phase "render"
    k = 0: controller.start(sensor.capture(frames))  # the t = 0 contour images, M(0)
    m = sensor.measure(frames)                   # the tip's pixels          phase "vision"
    cmd = controller.step(m.y, t[, arm_tip=m.arm_tip])  # u, status, info    phase "control"
    plant.command(cmd.u)  (plant.hold() unseen)  # differential IK           phase "ik"
    on_step(StepRecord)                          # log, video, progress      phase "log"
    ... end conditions ...
    plant.advance(dt)                            # servos + physics, ṙ = u   phase "physics"

The rendered episode (:mod:`stereo_servo.episode`), the kinematic plant
(:func:`stereo_servo.plant.simulate`) and the benchmark all run this loop; they differ in the
stages and the ``on_step`` hook. Timing is the :class:`PhaseTimer` the loop is given (nothing
patches module globals). Which controller outcomes end a run has one definition,
:attr:`Status.ends_episode`, which ``stop_when`` defaults to.

The stages cross the boundaries with typed exceptions: :class:`~stereo_servo.errors.IKError`
from ``plant.command`` ends the run ``ik_failure`` (after the step is logged),
:class:`~stereo_servo.errors.PhysicsError` from ``plant.advance`` and any other exception end it
``error`` (``catch=True``) or propagate (``catch=False``), Ctrl-C ends it ``interrupted``.
"""

from __future__ import annotations

import math
import time
import traceback
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Mapping, Protocol, runtime_checkable

import numpy as np

from .status import Status
from .errors import IKError, StereoServoError
from .polyline import Polyline

__all__ = [
    "PHASES",
    "Measurement",
    "Sensor",
    "Command",
    "Controller",
    "Plant",
    "StepRecord",
    "LoopEnd",
    "PhaseTimer",
    "StepLoop",
    "run_loop",
]

#: The phases of a control step, in order (the columns of :attr:`PhaseTimer.times`).
PHASES = ("render", "vision", "control", "ik", "log", "physics")


@dataclass(frozen=True)
class Measurement:
    """What a sensor measured at one step.

    Attributes:
        y: the tip's pixels [u1, v1, u2, v2] (4,), NaN in an image that does not see it.
        visible: (2,) whether each image sees the tip.
        detail: the sensor's own per-camera observations (the video overlay reads them), or None.
        arm_tip: the tip by the arm's forward kinematics from its joint sensors [m] (the base
            frame G_q's cameras are given in; :attr:`Plant.kinematic_tip`), filled in by the
            loop; None where the plant has no joints to read.
    """

    y: np.ndarray
    visible: np.ndarray
    detail: Any = None
    arm_tip: np.ndarray | None = None

    @property
    def seen(self) -> bool:
        """Both images see the tip (the controller runs only then)."""
        return bool(np.all(self.visible))


@runtime_checkable
class Sensor(Protocol):
    """Rendered images + vision, or the ideal projection of the true tip.

    A sensor may state its measurement noise as an attribute ``measurement_noise_px``: the
    1σ error [px] of its tip pixels and of its contour images across the curve, or None (not
    stated). The rendered sensor states ``vision.stated_noise_px`` (by default the vision's error
    as its benchmark measures it: :func:`stereo_servo.vision.stated_noise_px`). :func:`run_loop`
    hands it to a controller that has the same attribute, before its ``start``."""

    def acquire(self) -> Any:
        """This step's raw data (the two frames, say)."""

    def capture(self, frames: Any) -> tuple[Polyline, Polyline]:
        """The contour's image in each camera at t = 0, from ``frames`` (or its own capture)."""

    def measure(self, frames: Any) -> Measurement:
        """The tip's pixels in ``frames``."""


@runtime_checkable
class Command(Protocol):
    """A controller's answer at one step: the tip velocity ``u`` [m/s] (3,), never NaN; the
    outcome ``status``; and ``info``, a mapping the log and the overlay read by key (``yd``,
    ``e``, ``confidence``, ``falsified``; a controller gives what it has)."""

    u: np.ndarray
    status: Status

    @property
    def info(self) -> Mapping[str, Any]: ...


@runtime_checkable
class Controller(Protocol):
    """A control law on the model rig G_q: started with the t = 0 contour images, stepped
    with the tip's pixels."""

    def start(self, contours: tuple[Polyline, Polyline]) -> None: ...

    def step(self, y: np.ndarray, t: float) -> Command:
        """A law that uses the arm's own tip declares a keyword ``arm_tip`` too (``step(y, t,
        arm_tip=None)``): :func:`run_loop` then hands it :attr:`Measurement.arm_tip`."""


@runtime_checkable
class Plant(Protocol):
    """What moves the tip: differential IK + servos + MuJoCo, or ṙ = u."""

    @property
    def tip_position(self) -> np.ndarray:
        """The true tip [m] (ground truth, for metrics only)."""

    @property
    def kinematic_tip(self) -> np.ndarray | None:
        """The tip the arm's joint sensors and kinematic model put it at [m], or None (no joints)."""

    def command(self, u: np.ndarray) -> None:
        """Take the tip velocity ``u`` [m/s] for the coming step (IKError when it cannot)."""

    def hold(self) -> None:
        """No command this step (the tip is not seen, or the IK failed)."""

    def advance(self, dt: float) -> None:
        """Move on by ``dt`` [s] (PhysicsError when the physics goes wrong)."""


@dataclass(frozen=True)
class StepRecord:
    """One step, as the ``on_step`` hook sees it (after the command, before the plant moves)."""

    k: int
    t: float
    frames: Any
    measurement: Measurement
    command: Command | None  # None: the tip was not seen in both images
    tip: np.ndarray  # the true tip [m], before this step's motion
    contours: tuple[Polyline, Polyline]
    u: np.ndarray = field(default_factory=lambda: np.zeros(3))  # the velocity the plant was given [m/s]


@dataclass
class LoopEnd:
    """How a run ended: ``status`` (an episode status: a controller outcome's name,
    ``timeout``, ``tip_lost``, ``ik_failure``, ``interrupted`` or ``error``), ``steps`` logged,
    and for failures the message and traceback."""

    status: str
    steps: int
    last_command: Command | None = None
    error: str | None = None
    traceback: str | None = None


class PhaseTimer:
    """Per-step wall time [s] of each of :data:`PHASES` (a row per step that reached the plant's
    motion; NaN otherwise). Give the loop a subclass to time differently."""

    def __init__(self, steps: int, clock: Callable[[], float] = time.perf_counter) -> None:
        self.times = np.full((steps, len(PHASES)), np.nan)
        self._clock = clock
        self._row = np.full(len(PHASES), np.nan)
        self._t = 0.0

    def begin(self) -> None:
        self._row[:] = np.nan
        self._t = self._clock()

    def lap(self, phase: int) -> None:
        now = self._clock()
        self._row[phase] = now - self._t
        self._t = now

    def commit(self, k: int) -> None:
        if k < len(self.times):
            self.times[k] = self._row


def _default_stop(status: Status) -> bool:
    return status.ends_episode


class StepLoop:
    """The loop as a state machine, one step at a time: :meth:`observe` (acquire, at k = 0 the
    contours, measure), then :meth:`act` with the step's command (the plant's command, the
    record, the end conditions, the motion). :func:`run_loop` drives it with a
    :class:`Controller`; the Gymnasium environment (:mod:`stereo_servo.gym_env`) with a policy's
    actions. Either way the stages see the same calls in the same order.

    The arguments are :func:`run_loop`'s. Exceptions of the stages propagate (the driver turns
    them into ``error`` or ``interrupted``); :attr:`n_done` and :attr:`last_command` say how far
    the run got.
    """

    def __init__(self, sensor: Sensor, plant: Plant, *, steps: int, dt: float,
                 on_step: Callable[[StepRecord], None] | None = None,
                 stop_when: Callable[[Status], bool] = _default_stop, tip_lost_timeout_s: float = math.inf,
                 unseen: str = "hold", timer: PhaseTimer | None = None) -> None:
        if unseen not in ("hold", "coast"):
            raise ValueError(f"unseen must be 'hold' or 'coast', got {unseen!r}")
        self.sensor, self.plant = sensor, plant
        self.steps, self.dt = int(steps), float(dt)
        self.on_step, self.stop_when = on_step, stop_when
        self.tip_lost_timeout_s, self.unseen, self.timer = tip_lost_timeout_s, unseen, timer
        self.k = 0
        self.contours: tuple[Polyline, Polyline] | None = None
        self.n_done = 0
        self.last_command: Command | None = None
        self.end: LoopEnd | None = None
        self._status = "timeout"
        self._lost_since: float | None = None
        self._last_u: np.ndarray | None = None  # the last command while seen (coasting)
        self._current: tuple[Any, Measurement, np.ndarray] | None = None

    def _lap(self, phase: int) -> None:
        if self.timer is not None:
            self.timer.lap(phase)

    @property
    def t(self) -> float:
        """This step's time [s] (t = k·dt)."""
        return self.k * self.dt

    def observe(self) -> Measurement:
        """Step k's frames and measurement (at k = 0 first the contour images,
        :attr:`contours`). Call :meth:`act` next."""
        if self.end is not None:
            raise StereoServoError(f"the loop ended ({self.end.status}) at step {self.n_done}")
        if self._current is not None:
            raise StereoServoError(f"step {self.k} was observed already; act on it first")
        if self.timer is not None:
            self.timer.begin()
        frames = self.sensor.acquire()
        self._lap(0)
        if self.k == 0:  # t = 0: the contour images (M(0)) before the tip moves
            self.contours = self.sensor.capture(frames)
        m = self.sensor.measure(frames)
        arm = self.plant.kinematic_tip
        if arm is not None:
            m = replace(m, arm_tip=np.array(arm, dtype=float))
        self._lap(1)
        self._current = (frames, m, np.array(self.plant.tip_position, dtype=float))
        return m

    @property
    def frames(self) -> Any:
        """The frames of the step observed last."""
        return self._current[0] if self._current is not None else None

    def act(self, command: Command | None) -> LoopEnd | None:
        """Step k with ``command`` (ignored, None, while the tip is unseen in an image: the
        plant holds or coasts): command the plant, record the step, check the end conditions,
        and unless the run ends, move the plant on by dt. Returns the :class:`LoopEnd` when
        this step ended the run, else None."""
        if self._current is None:
            raise StereoServoError(f"step {self.k} was not observed; call observe() first")
        frames, m, tip = self._current
        self._current = None
        k, t = self.k, self.t
        if m.seen and command is not None:
            self._lost_since = None
            u = np.asarray(command.u, dtype=float)
            if u.shape != (3,) or not np.all(np.isfinite(u)):
                raise StereoServoError(f"controller returned a non-finite or malformed command u = {u} at t = {t:.3f} s")
            self._last_u = u
        else:
            command = None
            self._lost_since = t if self._lost_since is None else self._lost_since
            u = self._last_u if (self.unseen == "coast" and self._last_u is not None) else None
        self.last_command = command
        self._lap(2)
        ik_error: IKError | None = None
        if u is not None:
            try:
                self.plant.command(u)
            except IKError as exc:
                ik_error = exc
                self.plant.hold()
        else:
            self.plant.hold()
        self._lap(3)
        if self.on_step is not None:
            self.on_step(StepRecord(k=k, t=t, frames=frames, measurement=m, command=command, tip=tip,
                                    contours=self.contours,
                                    u=np.zeros(3) if u is None or ik_error is not None else np.array(u, float)))
        self.n_done = k + 1
        self._lap(4)

        if ik_error is not None:
            return self._finish("ik_failure", error=str(ik_error))
        if command is not None:
            if self.stop_when(command.status):
                return self._finish(command.status.value)
            if command.status.terminal:  # held on the contour: the run keeps the outcome's name
                self._status = command.status.value
        if self._lost_since is not None and t - self._lost_since >= self.tip_lost_timeout_s:
            return self._finish("tip_lost")
        if k == self.steps:
            return self._finish(self._status)
        self.plant.advance(self.dt)
        self._lap(5)
        if self.timer is not None:
            self.timer.commit(k)
        self.k += 1
        return None

    def _finish(self, status: str, **kw: Any) -> LoopEnd:
        self.end = LoopEnd(status, self.n_done, self.last_command, **kw)
        return self.end

    def fail(self, status: str, exc: BaseException | None = None) -> LoopEnd:
        """End the run ``status`` (``interrupted``, ``error``) after an exception of a stage."""
        if exc is None:
            return self._finish(status)
        return self._finish(status, error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())


def takes_arm_tip(controller: Controller) -> bool:
    """Whether ``controller.step`` declares the keyword ``arm_tip`` (a controller of an earlier
    version, or a user's, steps with ``(y, t)`` alone)."""
    import inspect

    try:
        return "arm_tip" in inspect.signature(controller.step).parameters
    except (TypeError, ValueError):
        return False


def run_loop(
    sensor: Sensor,
    controller: Controller,
    plant: Plant,
    *,
    steps: int,
    dt: float,
    on_step: Callable[[StepRecord], None] | None = None,
    stop_when: Callable[[Status], bool] = _default_stop,
    tip_lost_timeout_s: float = math.inf,
    unseen: str = "hold",
    timer: PhaseTimer | None = None,
    catch: bool = True,
) -> LoopEnd:
    """Run steps k = 0 … ``steps`` (t = k·dt) of sensor → controller → plant.

    Args:
        on_step: called once per step with its :class:`StepRecord` (log it, draw it).
        stop_when: which controller outcomes end the run (default: :attr:`Status.ends_episode`);
            a terminal outcome that does not end it (held on the contour) still names the run.
        tip_lost_timeout_s: the tip unseen in an image this long ends the run ``tip_lost``.
        unseen: while the tip is unseen (the controller has no measurement), ``"hold"`` the
            plant (no command) or ``"coast"`` on the last command (an occluder that moves with
            the arm, the wrist say, is left behind; a still arm would stay hidden).
        timer: records the phases' times (a :class:`PhaseTimer` of ``steps + 1`` rows).
        catch: turn exceptions into ``error`` (with the message and traceback) instead of raising.
    """
    loop = StepLoop(sensor, plant, steps=steps, dt=dt, on_step=on_step, stop_when=stop_when,
                    tip_lost_timeout_s=tip_lost_timeout_s, unseen=unseen, timer=timer)
    takes_arm = takes_arm_tip(controller)
    try:
        while True:
            m = loop.observe()
            if loop.k == 0:
                if hasattr(controller, "measurement_noise_px"):
                    controller.measurement_noise_px = getattr(sensor, "measurement_noise_px", None)
                controller.start(loop.contours)
            if not m.seen:
                cmd = None
            elif takes_arm:
                cmd = controller.step(m.y, loop.t, arm_tip=m.arm_tip)
            else:
                cmd = controller.step(m.y, loop.t)
            end = loop.act(cmd)
            if end is not None:
                return end
    except KeyboardInterrupt:
        return loop.fail("interrupted")
    except Exception as exc:  # noqa: BLE001 - the run ends "error" and the caller keeps its log
        if not catch:
            raise
        return loop.fail("error", exc)
