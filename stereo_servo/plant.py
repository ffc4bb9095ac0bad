"""Kinematic plant ṙ = u (paper §2) closed around the controller, for tests and figures.

The *true* rig G measures the tip, y = G(r) (eq. 1); the controller sees only the *model*
rig G_q and the contour's two images. The image contours are the true projections of the dense
3-D contour, resampled independently per image (their own spacing, start vertex and direction),
so nothing links the two parametrisations. The command is held over each sample (zero-order
hold): r_{k+1} = r_k + u_k dt.

Pure numpy; no MuJoCo, no images.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .camera import StereoRig
from .controllers.chang.config import ControllerConfig
from .controllers.chang.controller import StereoServoController
from .status import Status
from .loop import StepRecord, run_loop
from .plants import KinematicPlant
from .polyline import Polyline
from .sensors import IdealSensor

__all__ = ["PlantRun", "image_contours", "simulate", "simulate_scene"]


def image_contours(
    rig: StereoRig,
    dense_points: np.ndarray,
    closed: bool,
    *,
    spacing_px: tuple[float, float] = (0.8, 1.3),
    start_shift: tuple[float, float] = (0.0, 0.0),
    reverse: tuple[bool, bool] = (False, False),
) -> tuple[Polyline, Polyline]:
    """The contour's image in each camera of ``rig`` as independent polylines [px].

    ``dense_points`` (n, 3) is a dense ordered sampling of the 3-D contour. Each image is
    resampled to about ``spacing_px[i]`` px between vertices; a closed image starts
    ``start_shift[i]`` (fraction of its length) further along; ``reverse[i]`` flips its order.
    """
    out = []
    for i, cam in enumerate(rig.cameras):
        P = Polyline(cam.project(dense_points), closed=closed).resampled(spacing=spacing_px[i])
        V = P.vertices
        if closed and start_shift[i]:
            V = P.point_at(P.s + start_shift[i] * P.length)
        if reverse[i]:
            V = V[::-1]
        out.append(Polyline(V, closed=closed))
    return out[0], out[1]


@dataclass(frozen=True)
class PlantRun:
    """Per-step records of a kinematic-plant episode (n steps).

    Attributes:
        t: (n,) [s]; r: (n, 3) true tip [m]; y: (n, 4) measured pixels; yd: (n, 4) set-points;
        e: (n, 4) [px]; u: (n, 3) [m/s]; distance: (n,) 3-D distance of r to the contour [m];
        s_contour: (n,) arc length on the 3-D contour of the nearest point to r [m];
        status: (n,) Status values (strings); contours: the two image polylines;
        contour_3d: the dense 3-D contour polyline; final_status: the last status;
        confidence: (n,) the controller's per-step pairing confidence (see ``ControlStep``);
        controller: the controller that ran (its verdict's figures: ``unverified_fraction``,
        ``unverified_parts``, ``ambiguous_reason``; its tracker).
    """

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    yd: np.ndarray
    e: np.ndarray
    u: np.ndarray
    distance: np.ndarray
    s_contour: np.ndarray
    status: np.ndarray
    contours: tuple[Polyline, Polyline]
    contour_3d: Polyline
    final_status: Status
    confidence: np.ndarray | None = None
    controller: Any = None

    @property
    def speed(self) -> np.ndarray:
        """Tip speed ‖u‖ [m/s], (n,)."""
        return np.linalg.norm(self.u, axis=1)

    def contact_index(self, tol: float = 1e-3) -> int | None:
        """First step with 3-D distance below ``tol`` [m] (None if never)."""
        idx = np.flatnonzero(self.distance < tol)
        return int(idx[0]) if len(idx) else None

    def coverage(self, tol: float = 1e-3, bin_m: float = 5e-4) -> float:
        """Fraction of the 3-D contour's arc length visited within ``tol`` [m], in bins of at
        most ``bin_m`` [m] (:func:`stereo_servo.metrics.coverage`, the episode's definition)."""
        from .metrics import coverage

        return coverage(self.contour_3d, self.s_contour, self.distance, tol, bin_m)


def simulate(
    true_rig: StereoRig,
    model_rig: StereoRig,
    contour,
    r0: np.ndarray,
    *,
    config: ControllerConfig | None = None,
    duration_s: float = 30.0,
    rate_hz: float = 30.0,
    contours: tuple[Polyline, Polyline] | None = None,
    spacing_px: tuple[float, float] = (0.8, 1.3),
    start_shift: tuple[float, float] = (0.0, 0.37),
    reverse: tuple[bool, bool] = (False, False),
    stop_on_terminal: bool = True,
    stop_on_stuck: bool = True,
    noise_px: float = 0.0,
    seed: int = 0,
    controller=None,
    settings: dict | None = None,
) -> PlantRun:
    """Run the controller on the plant ṙ = u from ``r0`` [m].

    ``contour`` is a :mod:`stereo_servo.contour` curve (anything with ``closed`` and
    ``dense(spacing)``). ``contours`` overrides the generated image polylines. ``noise_px`` adds
    white Gaussian noise of that standard deviation [px] to each measured tip coordinate
    (``seed`` seeds it), a stand-in for the sub-pixel noise of segmentation.

    ``controller`` is Chang's with ``config`` (None), a registered ``controller.kind`` (a name,
    built from the ``[controller]`` table ``settings``; ``config`` gives ε in px), or any object
    with ``start(contours)`` and ``step(y, t)`` (:class:`stereo_servo.loop.Controller`).
    The sensor is :class:`~stereo_servo.sensors.IdealSensor`, the plant
    :class:`~stereo_servo.plants.KinematicPlant`, run by :func:`stereo_servo.loop.run_loop`.
    """
    if not (noise_px >= 0 and np.isfinite(noise_px)):
        raise ValueError(f"noise_px must be a finite number ≥ 0, got {noise_px}")
    closed = bool(contour.closed)
    dense = np.asarray(contour.dense(2e-4))
    c3 = Polyline(dense, closed=closed)
    exact = contours is None  # made here, the true rig's projections: the sensor states its noise
    if contours is None:
        contours = image_contours(
            true_rig, contour.dense(5e-4), closed, spacing_px=spacing_px, start_shift=start_shift, reverse=reverse
        )
    if controller is None:
        ctrl = StereoServoController(model_rig, config=config)
    elif isinstance(controller, str):
        from .controllers import default_settings, get_controller_kind

        ctrl = get_controller_kind(controller).build(model_rig, default_settings(controller, **(settings or {})),
                                                     (config or ControllerConfig()).epsilon_px)
    else:
        ctrl = controller
    dt = 1.0 / rate_hz
    n = int(round(duration_s * rate_hz)) + 1
    plant = KinematicPlant(r0)
    sensor = IdealSensor(true_rig, lambda: plant.r, contours, noise_px, np.random.default_rng(seed),
                         contours_exact=exact)
    rec = {k: [] for k in ("t", "r", "y", "yd", "e", "u", "d", "s", "status", "confidence")}

    def on_step(step: StepRecord) -> None:
        cmd = step.command
        info = cmd.info
        near = c3.nearest(step.tip)
        for key, val in (("t", step.t), ("r", step.tip), ("y", step.measurement.y),
                         ("yd", info.get("yd", np.full(4, np.nan))), ("e", info.get("e", np.full(4, np.nan))),
                         ("u", np.asarray(cmd.u, float)), ("d", near.distance), ("s", near.s),
                         ("status", cmd.status.value), ("confidence", info.get("confidence", np.nan))):
            rec[key].append(val)

    def stop_when(status: Status) -> bool:
        return (stop_on_terminal and status.terminal) or (stop_on_stuck and status is Status.STUCK)

    end = run_loop(sensor, ctrl, plant, steps=n - 1, dt=dt, on_step=on_step, stop_when=stop_when, catch=False)
    status = end.last_command.status if end.last_command is not None else Status.APPROACHING
    return PlantRun(
        t=np.array(rec["t"]), r=np.array(rec["r"]), y=np.array(rec["y"]), yd=np.array(rec["yd"]),
        e=np.array(rec["e"]), u=np.array(rec["u"]), distance=np.array(rec["d"]), s_contour=np.array(rec["s"]),
        status=np.array(rec["status"]), contours=contours, contour_3d=c3, final_status=status,
        confidence=np.array(rec["confidence"], float), controller=ctrl,
    )


def simulate_scene(scene, *, duration_s: float | None = None, **kw) -> PlantRun:
    """A scene on the kinematic plant: its true rig measures, its model rig G_q and its
    controller (``controller.kind``, built by the registry) steer, from its start tip, for its
    ``episode.duration_s`` at its control rate (``duration_s`` overrides). Other keywords go to
    :func:`simulate` (``noise_px``, default the scene's ``episode.plant_noise_px``; ``seed``,
    ``contours``, ...)."""
    from .controllers import build_controller

    ep = scene.config.episode
    kw.setdefault("noise_px", ep.plant_noise_px)
    return simulate(scene.rig, scene.model_rig, scene.contour, scene.start.tip_m, controller=build_controller(scene),
                    duration_s=ep.duration_s if duration_s is None else duration_s, rate_hz=ep.control_rate_hz, **kw)

