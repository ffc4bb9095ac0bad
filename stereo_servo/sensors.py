"""The loop's sensors (:class:`stereo_servo.loop.Sensor`): what the controller is allowed to see.

- :class:`RenderedSensor`: both cameras render the MuJoCo world (full frames, or after t = 0 a
  window around the predicted tip, :mod:`stereo_servo.roi`), the vision pipeline segments the
  tip in each, and at t = 0 the contours are captured from the images (M(0)).
- :class:`IdealSensor`: the true rig's projection of the true tip (optionally with white pixel
  noise) and given contour images: the paper's perfect measurements, for the kinematic plant.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from .camera import StereoRig
from .errors import VisionError
from .loop import Measurement
from .polyline import Polyline

# MuJoCo, the renderer and OpenCV are imported by the rendered sensor only, so that the ideal
# sensor (the kinematic plant's) stays numpy-only.

#: A bridged stretch still unconfirmed is looked at again after this long [s], the wait doubling
#: after each look that does not confirm it (a look extracts the centreline in a window, ~0.1 s
#: of CPU: a stretch the arm keeps hiding, or a bridge that is wrong, is looked at 6 times in
#: 45 s, not 90); how far [px] the tip's disk must stay from it for the look (next to the
#: sphere the tube is not measured); and the margin [px] of the window around it (the
#: centreline fit reads ±12 px along the tube).
BRIDGE_LOOK_PERIOD_S = 0.5
BRIDGE_TIP_CLEARANCE_PX = 8.0
BRIDGE_WINDOW_MARGIN_PX = 24.0

@dataclass
class _PendingBridge:
    """A bridged stretch not confirmed yet: its camera (index), polyline and interval, its log
    row in :attr:`RenderedSensor.bridges`, and the step of its next look."""

    camera: int
    polyline: object
    interval: tuple[float, float]
    log: dict
    next_step: int


__all__ = ["RenderedSensor", "IdealSensor", "add_pixel_noise", "add_sensor_noise", "arm_clear", "check_captured"]


def add_pixel_noise(images, sigma: float, rng: np.random.Generator):
    """Add Gaussian pixel noise of ``sigma`` grey levels (none when 0)."""
    if sigma <= 0:
        return images
    return tuple(np.clip(img + rng.normal(0.0, sigma, img.shape), 0, 255).astype(np.uint8) for img in images)


def add_sensor_noise(images, full_well_e: float, read_noise_e: float, bits: int, rng: np.random.Generator):
    """A sensor's noise on 8-bit renders (``render.sensor_noise``): a grey level g is the
    signal g/255 · ``full_well_e`` electrons; shot noise (Poisson, drawn as its Gaussian limit:
    above 10 e- the difference is below a grey level's worth of the noise) and Gaussian read
    noise are added, the ADC quantises to 2^``bits`` levels, and the result is shown as 8-bit.
    ``full_well_e`` = 0: the images as they are. Seeded by ``rng``."""
    if full_well_e <= 0:
        return images
    levels = float(2 ** int(bits) - 1)
    out = []
    for img in images:
        e = img.astype(np.float32) * np.float32(full_well_e / 255.0)
        e += np.sqrt(e) * rng.standard_normal(e.shape, dtype=np.float32)
        if read_noise_e > 0:
            e += np.float32(read_noise_e) * rng.standard_normal(e.shape, dtype=np.float32)
        dn = np.clip(np.rint(e * np.float32(levels / full_well_e)), 0.0, levels)
        out.append(np.clip(np.rint(dn * np.float32(255.0 / levels)), 0, 255).astype(np.uint8))
    return tuple(out) if isinstance(images, tuple) else out


@contextmanager
def arm_clear(world, clear: bool = True):
    """The survey pose of ``vision.capture = "survey"``: the arm moved out of both cameras'
    views (its base shifted far away; joints, velocities and servo targets untouched) for the
    duration of the block, then moved back, as a cell would capture the contour before the
    arm goes in. Nothing of the episode's physics changes."""
    if not clear:
        yield
        return
    import mujoco

    m, d = world.model, world.data
    root = int(m.jnt_bodyid[m.dof_jntid[world.dof_adr[0]]])
    while m.body_parentid[root] != 0:
        root = int(m.body_parentid[root])
    saved = m.body_pos[root].copy()
    try:
        m.body_pos[root] = saved + np.array([0.0, 0.0, -100.0])  # 100 m under the floor
        mujoco.mj_kinematics(m, d)
        yield
    finally:
        m.body_pos[root] = saved
        mujoco.mj_forward(m, d)


def check_captured(camera: str, obs, closed: bool, survey: bool) -> None:
    """The contour's image at t = 0 must be one curve, closed like the contour; otherwise
    say what is wrong and the likely cause (never the controller's pairing)."""
    n = len(obs.pieces)
    if n == 1 and obs.pieces[0].closed == closed:
        return
    what = (f"splits into {n} pieces" if n != 1 else "is an open curve though the contour is closed" if closed
            else "is a closed curve though the contour is open")
    if survey:
        cause = ("with the arm moved clear: something else hides part of it, it leaves the view, "
                 "or it crosses itself where the vision cannot follow it")
    else:
        cause = ("part of it is hidden, most likely by the arm at its start pose, or leaves the view; "
                 "capture it with the arm moved clear (vision.capture = \"survey\") or start the tip elsewhere")
    raise VisionError(f"camera '{camera}': the contour's image at t = 0 {what}: {cause}; "
                      "the controller needs one whole curve per image")


class RenderedSensor:
    """Rendered frames of the scene's true cameras and the OpenCV pipeline.

    Args:
        scene: the scene (its rig, settings and contour's closedness).
        world: the MuJoCo world the cameras render.
        rng: the pixel-noise generator (``vision.noise_sigma``).
    """

    def __init__(self, scene, world, rng: np.random.Generator, renderer_class=None) -> None:
        from .exposure import QposHistory, exposed, exposure_samples
        from .render import StereoRenderer, resolve_parallel

        #: the renderer class (a subclass of StereoRenderer edits what the cameras read out)
        self.renderer_class = StereoRenderer if renderer_class is None else renderer_class
        from .roi import RoiReadout, roi_size
        from .vision import DEFAULT_VISION_CONFIG, TipTracker

        self.scene = scene
        self.world = world
        self._rng = rng
        self._sigma = scene.config.vision.noise_sigma
        #: the 1σ error it states for its tip pixels and contour images [px]
        #: (``vision.stated_noise_px``; :func:`stereo_servo.vision.stated_noise_px`)
        self.measurement_noise_px: float = float(scene.config.vision.stated_noise_px)
        rset = scene.config.render
        self._rset = rset
        self.bridged_px: dict[str, float] = {}  # per camera: the t = 0 contour bridged across occluders [px]
        self.bridges: list[dict] = []  # per bridged stretch: what the later looks at it found (metrics)
        self._pending: list[_PendingBridge] = []
        self._step = 0
        rate = scene.config.episode.control_rate_hz
        self._look_every = max(int(round(BRIDGE_LOOK_PERIOD_S * rate)), 1)  # [steps]
        self._dt = 1.0 / rate
        self.trackers = [TipTracker(DEFAULT_VISION_CONFIG, camera=c.name) for c in scene.rig.cameras]
        self._light_changes = bool(rset.light_level_end) or bool(np.any(rset.light_direction_end))
        n = exposure_samples(rset.exposure_ms, scene.config.episode.physics_dt_s)
        if n > 1:  # motion blur: the images average the arm's states over the exposure
            world.qpos_history = QposHistory(n, world.data.qpos)
            self.renderer = exposed(self.renderer_class)(world, samples=rset.samples)
        else:
            self.renderer = self.renderer_class(world, samples=rset.samples,
                                                parallel=resolve_parallel(rset.parallel, world.model))
        self.readout = RoiReadout(self.renderer, self.trackers,
                                  roi_size(scene.settings, scene.resolution) if rset.roi else None,
                                  noise=self._noise)

    def _noise(self, images):
        """The sensor's noise (``render.sensor_noise``), then the pixel noise (``vision.noise_sigma``)."""
        sn = self._rset.sensor_noise
        images = add_sensor_noise(images, sn.full_well_e, sn.read_noise_e, sn.bits, self._rng)
        return add_pixel_noise(images, self._sigma, self._rng)

    def acquire(self) -> tuple[np.ndarray, ...]:
        if self._light_changes:
            from .world import set_lighting

            set_lighting(self.world, self._step * self._dt)
        return self.readout.render()

    def capture(self, frames) -> tuple[Polyline, Polyline]:
        """The contours from this first frame, or (``vision.capture = "survey"``, or other
        ``render.capture_samples``) from a frame rendered for the capture."""
        from .vision import DEFAULT_VISION_CONFIG, capture_contours

        scene, rset = self.scene, self._rset
        still = frames
        survey = scene.config.vision.capture == "survey"
        if survey or rset.capture_samples != rset.samples:
            with arm_clear(self.world, survey), self.renderer_class(self.world, samples=rset.capture_samples) as cap:
                still = self._noise(cap.render())
        contours = capture_contours({c.name: img for c, img in zip(scene.rig.cameras, still)},
                                    DEFAULT_VISION_CONFIG, closed_hint=scene.contour.closed)
        polylines = []
        self.bridged_px = {}
        self.bridges, self._pending = [], []
        for i, c in enumerate(scene.rig.cameras):
            obs = contours[c.name]
            try:
                check_captured(c.name, obs, scene.contour.closed, survey)
                polylines.append(obs.pieces[0].polyline())
                self.bridged_px[c.name] = 0.0
            except VisionError as exc:
                joined = self._join(obs, scene.contour.closed)
                if joined.polyline is None:
                    raise VisionError(f"{exc} (joining the pieces across the gap failed: {joined.why})") from None
                polylines.append(joined.polyline)
                self.bridged_px[c.name] = joined.polyline.unobserved_px
                for iv in joined.polyline.bridged:
                    log = {"camera": c.name, "s0_px": iv[0], "s1_px": iv[1], "length_px": iv[1] - iv[0],
                           "status": "unchecked", "looks": 0, "confirmed_t_s": None, "max_offset_px": None}
                    self.bridges.append(log)
                    if scene.config.vision.bridge_confirm_px > 0:
                        self._pending.append(_PendingBridge(i, joined.polyline, iv, log, self._look_every))
        return polylines[0], polylines[1]

    def _join(self, obs, closed: bool):
        """The pieces of a contour image split by an occluder joined into one curve
        (:mod:`stereo_servo.bridging`; ``vision.max_bridge_px = 0`` never joins)."""
        from .bridging import JoinResult, join_pieces

        gap = self.scene.config.vision.max_bridge_px
        if gap <= 0 or not obs.pieces:
            return JoinResult(None, "vision.max_bridge_px = 0" if gap <= 0 else "no piece")
        if any(p.closed for p in obs.pieces):  # a closed loop is not a split curve: nothing to bridge
            return JoinResult(None, "a piece is itself a closed curve")
        return join_pieces(obs.pieces, closed, max_gap_px=gap)

    def measure(self, frames) -> Measurement:
        obs, _ = self.readout.measure(frames)
        if any(self._step >= b.next_step for b in self._pending):
            self._look_again(obs)
        self._step += 1
        visible = np.array([o.visible for o in obs])
        y = np.concatenate([o.center_px if o.visible else np.full(2, np.nan) for o in obs])
        return Measurement(y=y, visible=visible, detail=obs)

    def _look_again(self, tips) -> None:
        """Render a window over each bridged stretch still unconfirmed, its camera's tip clear
        of it, and compare the centreline seen there with the bridge
        (:func:`~stereo_servo.bridging.check_bridge`); a match takes the stretch off its
        polyline's unobserved list, the verdict's input. The window is rendered with the
        episode's renderer and pixel noise, as a camera would read that region; nothing else
        of the loop changes."""
        from .bridging import check_bridge
        from .render import window_around
        from .vision import DEFAULT_VISION_CONFIG, extract_contour

        W, H = self.readout.resolution
        tol = self.scene.config.vision.bridge_confirm_px
        still = []
        for b in self._pending:
            if self._step < b.next_step:
                still.append(b)
                continue
            iv, log = b.interval, b.log
            pts = b.polyline.point_at(np.linspace(iv[0], iv[1], max(int(iv[1] - iv[0]), 1) + 1))
            tip = tips[b.camera]
            if tip.visible:
                r = tip.radius_px if tip.radius_px is not None else 0.0
                if float(np.min(np.hypot(*(pts - tip.center_px).T))) < r + BRIDGE_TIP_CLEARANCE_PX:
                    still.append(b)  # the tip sits on the stretch: look later
                    continue
            # a square window over the stretch and its margin, its side a multiple of 32 px
            # (the renderer keeps one offscreen buffer per window size)
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            side = 32 * int(np.ceil((float(np.max(hi - lo)) + 2 * BRIDGE_WINDOW_MARGIN_PX) / 32.0))
            win = window_around((lo + hi) / 2.0, side, (W, H))
            name = self.renderer.cameras[b.camera]
            img = add_pixel_noise((self.renderer.render_camera(name, win),), self._sigma, self._rng)[0]
            seen = extract_contour(img, DEFAULT_VISION_CONFIG, closed_hint=False, camera=name)
            chk = check_bridge(b.polyline, iv, [p.vertices + win[:2] for p in seen.pieces], tol_px=tol)
            log["looks"] += 1
            log["status"] = chk.status
            if chk.status == "confirmed":
                b.polyline.confirm(iv)
                log["confirmed_t_s"] = self._step * self._dt
                log["max_offset_px"] = chk.max_offset_px
                continue
            if np.isfinite(chk.max_offset_px):
                best = log["max_offset_px"]
                log["max_offset_px"] = chk.max_offset_px if best is None else min(best, chk.max_offset_px)
            b.next_step = self._step + self._look_every * 2 ** log["looks"]
            still.append(b)
        self._pending = still

    @property
    def whole_frames(self) -> bool:
        """Every step renders whole camera frames (no region-of-interest readout)."""
        return self.readout.size is None

    def stats(self):
        return self.readout.stats()

    def close(self) -> None:
        self.renderer.close()


class IdealSensor:
    """The true rig's projection y = G(r) of the plant's true tip (eq. 1), with white Gaussian
    noise of ``noise_px`` [px] per coordinate (``rng``), and given contour images.

    ``contours_exact``: the contour images are the true rig's projections of the contour (as
    :func:`stereo_servo.plant.simulate` makes them). Then the sensor states its measurement
    noise, ``measurement_noise_px = noise_px``; otherwise (contours of unknown accuracy) None."""

    def __init__(self, rig: StereoRig, tip: Callable[[], np.ndarray], contours: Sequence[Polyline],
                 noise_px: float = 0.0, rng: np.random.Generator | None = None, *,
                 contours_exact: bool = False) -> None:
        if not (noise_px >= 0 and np.isfinite(noise_px)):
            raise ValueError(f"noise_px must be a finite number ≥ 0, got {noise_px}")
        self.rig = rig
        self._tip = tip
        self._contours = (contours[0], contours[1])
        self.noise_px = float(noise_px)
        self.measurement_noise_px: float | None = self.noise_px if contours_exact else None
        self._rng = rng if rng is not None else np.random.default_rng(0)

    def acquire(self) -> np.ndarray:
        y = self.rig.project(self._tip())
        if self.noise_px > 0:
            y = y + self._rng.normal(0.0, self.noise_px, 4)
        return y

    def capture(self, frames) -> tuple[Polyline, Polyline]:
        return self._contours

    def measure(self, frames) -> Measurement:
        return Measurement(y=np.asarray(frames, float), visible=np.ones(2, dtype=bool))
