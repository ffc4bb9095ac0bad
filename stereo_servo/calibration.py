"""A camera model from calibration, as a user would get one: ``stereo-servo calibrate``.

The arm carries a ChArUco board (:class:`Board`, OpenCV's ``aruco``) on its flange through
automatically chosen poses (:func:`choose_poses`); both cameras photograph it (rendered through
their true lenses, with the scene's sensor noise); OpenCV finds the board's corners
(:func:`detect`). Then (:func:`solve`):

1. each camera's intrinsics and distortion from its views (``cv2.calibrateCamera``, Zhang's
   method; k1, k2, p1, p2 estimated, k3 held at 0 as OpenCV advises for ordinary lenses);
2. each camera's pose in the robot's base frame and the board's mount on the flange from the
   views and the arm's joint angles (``cv2.calibrateRobotWorldHandEye``: the camera is fixed
   and the board rides on the hand, so the board plays the "world" and the flange the base);
3. one least-squares refinement of everything together (both cameras and the one mount)
   over every detected corner, with each parameter's standard deviation from its Jacobian.

The board's mount on the flange is known only to a tolerance (``mount_tolerance_mm``,
``mount_tolerance_deg``): the true mount is the nominal one moved by a seeded error that
large, and the calibration estimates it. The poses are chosen with the scene's approximate
model (``model_error``: where the user believes the cameras are), never the true rig.

A calibration that cannot be trusted raises :class:`~stereo_servo.errors.CalibrationError`
with the reason: too few boards seen by a camera, a degenerate pose set (a parameter
determined worse than :data:`MAX_SIGMA`), a reprojection RMS over :data:`MAX_RMS_PX`.
:func:`write_model` writes the file atomically: nothing partial is ever left.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .camera import CameraSpec
from .errors import CalibrationError, IKError
from .scene import Scene

__all__ = ["Board", "CalibrationOptions", "Detection", "CameraResult", "Calibration", "calibrate",
           "choose_poses", "capture", "detect", "solve", "write_model", "MAX_RMS_PX", "MAX_SIGMA"]

log = logging.getLogger(__name__)

#: A calibration whose corners reproject worse than this (RMS) is refused [px].
MAX_RMS_PX = 1.0
#: The largest standard deviation accepted per parameter: relative focal length, principal
#: point [px], camera position [mm] and rotation [deg]. Beyond: a degenerate pose set.
MAX_SIGMA = {"focal_pct": 0.5, "principal_px": 5.0, "position_mm": 5.0, "rotation_deg": 0.2}


@dataclass(frozen=True)
class Board:
    """A ChArUco board (OpenCV's ``aruco``): a chessboard with ArUco markers in its white
    squares, printed with a white margin and carried on the flange, its printed face outwards
    along the flange's +z, ``standoff_m`` beyond the flange (clear of the tool's tip)."""

    squares: tuple[int, int] = (7, 5)  # (columns, rows) of squares
    square_m: float = 0.03  # [m] side of a chessboard square
    marker_m: float = 0.022  # [m] side of an ArUco marker
    margin_m: float = 0.015  # [m] white margin around the squares
    dictionary: str = "DICT_5X5_100"
    standoff_m: float = 0.16  # [m] flange to the board's face along the flange's +z
    texture_px_per_square: int = 128

    def cv_board(self):
        import cv2

        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(tuple(self.squares), self.square_m, self.marker_m, d)

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) of the squares' area [m]."""
        return self.squares[0] * self.square_m, self.squares[1] * self.square_m

    @property
    def corners(self) -> np.ndarray:
        """The inner chessboard corners (n, 3) in the board frame [m] (OpenCV's: x along the
        columns, y down the rows, z into the board; origin at the squares' outer corner),
        indexed by ChArUco id."""
        return np.asarray(self.cv_board().getChessboardCorners(), float)

    @property
    def outline(self) -> np.ndarray:
        """The printed sheet's four corners (4, 3) in the board frame [m], margin included."""
        w, h = self.size_m
        m = self.margin_m
        return np.array([[-m, -m, 0.0], [w + m, -m, 0.0], [w + m, h + m, 0.0], [-m, h + m, 0.0]])

    def image(self) -> np.ndarray:
        """The printed sheet (grey, uint8), margin included, for the texture."""
        ppm = self.texture_px_per_square / self.square_m
        w, h = self.size_m
        m_px = int(round(self.margin_m * ppm))
        size = (int(round(w * ppm)) + 2 * m_px, int(round(h * ppm)) + 2 * m_px)
        return self.cv_board().generateImage(size, marginSize=m_px, borderBits=1)

    def nominal_mount(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, t): the board frame in the flange frame as designed: the face outwards along the
        flange's +z (the board's z, into the board, is the flange's −z), the squares' centre on
        the flange's axis at ``standoff_m``."""
        R = np.diag([1.0, -1.0, -1.0])
        w, h = self.size_m
        t = np.array([0.0, 0.0, self.standoff_m]) - R @ np.array([w / 2, h / 2, 0.0])
        return R, t

    def describe(self) -> str:
        return (f"ChArUco {self.squares[0]}×{self.squares[1]} squares of {self.square_m * 1e3:g} mm, "
                f"{self.marker_m * 1e3:g}-mm markers ({self.dictionary}), {self.standoff_m * 1e3:g} mm off the flange")


@dataclass(frozen=True)
class CalibrationOptions:
    """How ``stereo-servo calibrate`` goes about it (the CLI's options)."""

    poses: int = 20  # board poses to capture
    mount_tolerance_mm: float = 2.0  # [mm] how far the true mount may be from the nominal
    mount_tolerance_deg: float = 1.0  # [deg] and how much turned
    max_tilt_deg: float = 40.0  # [deg] the boards' tilt from facing the cameras, at most
    seed: int = 0
    min_corners: int = 12  # a view counts with at least this many corners found
    min_views: int = 6  # per camera
    board: Board = field(default_factory=Board)

    def check(self) -> None:
        """ValueError naming the option and what is allowed."""
        if not 3 <= self.poses <= 500:
            raise ValueError(f"--poses must be in [3, 500], got {self.poses}")
        if not 0 <= self.mount_tolerance_mm <= 50:
            raise ValueError(f"--mount-tolerance-mm must be in [0, 50], got {self.mount_tolerance_mm:g}")
        if not 0 <= self.mount_tolerance_deg <= 20:
            raise ValueError(f"--mount-tolerance-deg must be in [0, 20], got {self.mount_tolerance_deg:g}")
        if not 0 <= self.max_tilt_deg <= 60:
            raise ValueError(f"--max-tilt-deg must be in [0, 60], got {self.max_tilt_deg:g}")


# --- geometry helpers ----------------------------------------------------------------------


def _rot(rvec: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.Rodrigues(np.asarray(rvec, float).reshape(3))[0]


def _rvec(R: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.Rodrigues(np.asarray(R, float))[0].reshape(3)


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def true_mount(options: CalibrationOptions) -> tuple[np.ndarray, np.ndarray]:
    """The mount the simulated board really has: the nominal moved by a seeded error within
    the tolerances (a random direction, a random size up to each tolerance)."""
    from .camera import rotation_about

    R0, t0 = options.board.nominal_mount()
    rng = np.random.default_rng([options.seed, 0xCA11B])
    axis = rng.normal(size=3)
    dR = rotation_about(axis, np.radians(options.mount_tolerance_deg) * rng.uniform(0.5, 1.0))
    d = rng.normal(size=3)
    dt = d / np.linalg.norm(d) * options.mount_tolerance_mm * 1e-3 * rng.uniform(0.5, 1.0)
    return dR @ R0, t0 + dt


# --- the board in the world ----------------------------------------------------------------


def add_board(spec, scene: Scene, board: Board, mount: tuple[np.ndarray, np.ndarray]) -> None:
    """Put the printed board on the robot's flange of ``spec`` (an MjSpec of the scene) at
    ``mount`` (R, t: board frame in the flange frame), and take the contour's part away (the
    cell is calibrated before the part goes in)."""
    import mujoco

    from .robots import get_robot

    img = board.image()
    tex = spec.add_texture(name="calibration_board", type=mujoco.mjtTexture.mjTEXTURE_2D, width=img.shape[1],
                           height=img.shape[0], nchannel=3)
    tex.data = np.repeat(img[:, :, None], 3, axis=2).tobytes()
    mat = spec.add_material(name="calibration_board", emission=0.35, specular=0.0, shininess=0.0)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    V = board.outline
    F = np.array([[0, 2, 1], [0, 3, 2]])  # seen from the board's −z side: the printed face
    TC = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])  # texture row 0 at the sheet's top (y = −m)
    mesh = spec.add_mesh(name="calibration_board", uservert=V.ravel().tolist(), userface=F.ravel().tolist(),
                         usertexcoord=TC.ravel().tolist())
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
    R, t = mount
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(R, float).flatten())
    body = spec.body(get_robot(scene.robot).flange).add_body(name="calibration_board", pos=list(t), quat=list(q))
    body.explicitinertial = True  # a 0.2-kg plate (a flat mesh has no volume to derive it from)
    body.mass = 0.2
    body.inertia = [2e-3, 2e-3, 4e-3]
    body.add_geom(name="calibration_board", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name, material=mat.name,
                  contype=0, conaffinity=0, density=0.0)
    spec.delete(spec.body("contour"))


# --- poses ---------------------------------------------------------------------------------


def flange_pose_ik(arm, R: np.ndarray, p: np.ndarray, q0: np.ndarray, iters: int = 100) -> np.ndarray | None:
    """Joint angles putting the flange at (R, p) in the world (damped Gauss–Newton on the 6-D
    pose error, within the joint limits), or None where it does not converge to 1e-7."""
    import pinocchio as pin

    target = pin.SE3(np.asarray(R, float), np.asarray(p, float))
    q = np.clip(np.asarray(q0, float), arm.lower, arm.upper)
    for _ in range(iters):
        arm.forward(q)
        err = pin.log6(arm.data.oMf[arm.tool0_frame].actInv(target)).vector
        if np.linalg.norm(err) < 1e-7:
            return q
        J = pin.computeFrameJacobian(arm.model, arm.data, q, arm.tool0_frame, pin.ReferenceFrame.LOCAL)
        dq = J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), err)
        dq *= min(1.0, 0.5 / max(float(np.abs(dq).max()), 1e-12))
        q = np.clip(q + dq, arm.lower, arm.upper)
    return None


def _frame(z: np.ndarray, roll: float) -> np.ndarray:
    """A rotation whose third column is ``z``, turned by ``roll`` about it."""
    from .camera import rotation_about

    z = z / np.linalg.norm(z)
    ref = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(ref, z)
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    return rotation_about(z, roll) @ R


def choose_poses(scene: Scene, options: CalibrationOptions, arm=None) -> list[np.ndarray]:
    """``options.poses`` joint configurations that put the board, seen through the scene's
    approximate model (``model_rig``), wholly inside both images (a 20-px margin), facing
    both cameras within 65°, above the floor and reachable; spread over the working volume
    (around the contour, ±0.1 m in depth) and over tilts up to ``max_tilt_deg``, the most
    varied ones picked (farthest-point sampling of position and normal).

    Raises CalibrationError when fewer than ``options.poses`` such poses can be found."""
    from .robots import get_robot
    from .robots.base import load_arm

    robot = get_robot(scene.robot)
    arm = load_arm(robot) if arm is None else arm
    board = options.board
    R_fb, t_fb = options.board.nominal_mount()
    cams = scene.model_rig.cameras
    pts = np.asarray(scene.contour.dense(1e-3))
    centre = 0.5 * (pts.min(0) + pts.max(0))
    extent = max(0.06, 0.5 * float(np.linalg.norm(pts.max(0) - pts.min(0))))
    mid = np.mean([c.position for c in cams], axis=0)
    to_cams = (mid - centre) / np.linalg.norm(mid - centre)
    u1 = np.cross(to_cams, [0.0, 0.0, 1.0])
    u1 = u1 / np.linalg.norm(u1) if np.linalg.norm(u1) > 1e-6 else np.array([0.0, 1.0, 0.0])
    u2 = np.cross(to_cams, u1)
    rng = np.random.default_rng([options.seed, 0x905E5])
    outline = board.outline
    feasible: list[tuple[np.ndarray, np.ndarray]] = []
    q_seed = robot.home.copy()
    want = 6 * options.poses
    tries = 0
    while len(feasible) < want and tries < 60 * options.poses:
        tries += 1
        c = centre + extent * (rng.uniform(-1, 1) * u1 + rng.uniform(-1, 1) * u2) + rng.uniform(-0.1, 0.1) * to_cams
        tilt = np.radians(options.max_tilt_deg) * np.sqrt(rng.uniform(0.0, 1.0))
        axis = rng.normal(size=3)
        axis -= (axis @ to_cams) * to_cams
        from .camera import rotation_about

        z = rotation_about(axis, tilt) @ to_cams if tilt > 0 else to_cams  # the face's normal, towards the cameras
        R_wf = _frame(z, rng.uniform(-np.pi / 4, np.pi / 4))
        p_wf = c - board.standoff_m * z
        R_wb, p_wb = R_wf @ R_fb, R_wf @ t_fb + p_wf
        corners = outline @ R_wb.T + p_wb
        if corners[:, 2].min() < 0.02:
            continue
        ok = True
        for cam in cams:
            if not cam.in_view(corners, 20.0).all():
                ok = False
                break
            view = cam.position - c
            if np.degrees(np.arccos(np.clip(z @ view / np.linalg.norm(view), -1, 1))) > 65.0:
                ok = False
                break
        if not ok:
            continue
        q = flange_pose_ik(arm, R_wf, p_wf, q_seed)
        if q is None:
            q = flange_pose_ik(arm, R_wf, p_wf, robot.home)
        if q is None:
            continue
        feasible.append((q, np.concatenate([(c - centre) / extent, 2.0 * z])))
    if len(feasible) < options.poses:
        raise CalibrationError(
            f"found only {len(feasible)} reachable board poses in view of both cameras (of {tries} tried) for the "
            f"{options.poses} asked; lower --poses or --max-tilt-deg, or move the cameras' view onto the arm's reach")
    feats = np.array([f for _, f in feasible])
    chosen = [int(np.argmin(np.linalg.norm(feats[:, 3:] - 2.0 * to_cams, axis=1)))]  # start facing the cameras
    dist = np.linalg.norm(feats - feats[chosen[0]], axis=1)
    while len(chosen) < options.poses:
        i = int(np.argmax(dist))
        chosen.append(i)
        dist = np.minimum(dist, np.linalg.norm(feats - feats[i], axis=1))
    return [feasible[i][0] for i in chosen]


# --- capture and detection -----------------------------------------------------------------


@dataclass(frozen=True)
class Detection:
    """The board's corners found in one image: ids (n,) into :attr:`Board.corners`, pixels (n, 2)."""

    ids: np.ndarray
    pixels: np.ndarray


def detect(image: np.ndarray, board: Board) -> Detection | None:
    """The ChArUco corners in an RGB image (OpenCV's ``CharucoDetector``, then ``cornerSubPix``
    on the grey image with a window a sixth of a square's image), or None where none is found."""
    import cv2

    grey = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board.cv_board()).detectBoard(grey)
    if ids is None or len(ids) < 4:
        return None
    pts = corners.reshape(-1, 2).astype(np.float32)
    if len(pts) >= 2:  # the squares' size in the image sets the refinement window
        sq = np.median(np.linalg.norm(np.diff(pts, axis=0), axis=1))
        win = int(np.clip(sq / 6.0, 2, 7))
    else:
        win = 3
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    pts = cv2.cornerSubPix(grey, pts.reshape(-1, 1, 2), (win, win), (-1, -1), crit).reshape(-1, 2)
    return Detection(ids=ids.reshape(-1).astype(int), pixels=pts.astype(float))


def capture(scene: Scene, qs: Sequence[np.ndarray], options: CalibrationOptions,
            mount: tuple[np.ndarray, np.ndarray]) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[list[Detection | None]], list]:
    """Photograph the board at each configuration of ``qs`` with both true cameras (their
    lenses, the scene's anti-aliasing and sensor noise, seeded): the flange poses (R, p) from
    the arm's kinematics, each camera's detections per pose, and the images."""
    from .render import StereoRenderer
    from .robots import get_robot
    from .robots.base import load_arm
    from .sensors import add_sensor_noise
    from .world import build_spec, build_world

    spec = build_spec(scene)
    add_board(spec, scene, options.board, mount)
    world = build_world(scene, spec)
    arm = load_arm(get_robot(scene.robot))
    sn = scene.config.render.sensor_noise
    rng = np.random.default_rng([options.seed, 0x1A6E5])
    flange, found, images = [], [[], []], []
    with StereoRenderer(world) as renderer:
        for q in qs:
            world.set_q(q)
            arm.forward(q)
            M = arm.data.oMf[arm.tool0_frame]
            flange.append((M.rotation.copy(), M.translation.copy()))
            imgs = add_sensor_noise(renderer.render(), sn.full_well_e, sn.read_noise_e, sn.bits, rng)
            images.append(imgs)
            for c, img in enumerate(imgs):
                found[c].append(detect(img, options.board))
    return flange, found, images


# --- the solve -----------------------------------------------------------------------------


@dataclass
class CameraResult:
    """One camera's calibration: the model (:class:`CameraSpec`), its fit and its errors."""

    camera: CameraSpec
    views: int  # poses in which it saw the board
    corners: int
    rms_px: float
    sigma: dict[str, float]  # one standard deviation per parameter group (MAX_SIGMA's keys)
    error: dict[str, Any] = field(default_factory=dict)  # against the true rig (a simulator's privilege)


@dataclass
class Calibration:
    """The whole result: both cameras, the estimated mount, the overall RMS."""

    scene: str
    cameras: tuple[CameraResult, CameraResult]
    mount: tuple[np.ndarray, np.ndarray]
    mount_error: dict[str, float]
    rms_px: float
    poses: int
    options: CalibrationOptions
    command: str = ""

    @property
    def rig(self):
        from .camera import StereoRig

        return StereoRig(tuple(c.camera for c in self.cameras))


def _project(points_w: np.ndarray, rvec: np.ndarray, tvec: np.ndarray, k: np.ndarray) -> np.ndarray:
    import cv2

    K = np.array([[k[0], 0.0, k[2]], [0.0, k[1], k[3]], [0.0, 0.0, 1.0]])
    dist = np.array([k[4], k[5], k[6], k[7], 0.0])
    uv, _ = cv2.projectPoints(points_w.reshape(-1, 1, 3), rvec, tvec, K, dist)
    return uv.reshape(-1, 2)


_DEGENERATE = ("a degenerate pose set: the boards must be seen at several tilts (rotations about at least two "
               "axes) and positions; raise --max-tilt-deg or capture more poses")


def _cv_reason(exc: Exception) -> str:
    """OpenCV's own reason, without its source path: the text after ``error: (-N:Kind)``."""
    import re

    text = " ".join(str(exc).split()) or type(exc).__name__
    m = re.search(r"error: \(-?\d+:[^)]*\)\s*(.*?)(?: in function .*)?$", text)
    return m.group(1) if m else text


def solve(scene: Scene, flange: Sequence[tuple[np.ndarray, np.ndarray]], found: Sequence[Sequence[Detection | None]],
          options: CalibrationOptions) -> tuple[tuple[CameraResult, CameraResult], tuple[np.ndarray, np.ndarray], float]:
    """Both cameras' models and the board's mount from the detections (see the module's doc).

    Raises CalibrationError with the reason where the result cannot be trusted."""
    import cv2
    from scipy.optimize import least_squares

    board = options.board
    obj = board.corners
    W, H = scene.resolution
    names = scene.rig.names
    per_cam = []
    for c, name in enumerate(names):
        views = [i for i, d in enumerate(found[c]) if d is not None and len(d.ids) >= options.min_corners]
        if len(views) < options.min_views:
            raise CalibrationError(
                f"too few boards seen: camera {name!r} found {options.min_corners} or more of the board's "
                f"{len(obj)} corners in {len(views)} of {len(found[c])} poses, and a calibration needs "
                f"{options.min_views}; capture more poses (--poses) or bring the board into its view")
        o = [obj[found[c][i].ids].astype(np.float32) for i in views]
        p = [found[c][i].pixels.astype(np.float32) for i in views]
        try:
            rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(o, p, (W, H), None, None, flags=cv2.CALIB_FIX_K3)
        except cv2.error as exc:
            raise CalibrationError(f"camera {name!r}: OpenCV's calibrateCamera failed ({_cv_reason(exc)}): "
                                   f"{_DEGENERATE}") from None
        if not np.isfinite(rms) or not np.all(np.isfinite(K)):
            raise CalibrationError(f"camera {name!r}: OpenCV's calibrateCamera did not converge: {_DEGENERATE}")
        R_bc = [_rot(r) for r in rvecs]  # board → camera
        t_bc = [np.asarray(t, float).reshape(3) for t in tvecs]
        R_wf = [flange[i][0] for i in views]
        t_wf = [flange[i][1] for i in views]
        # Eye-to-hand: cTboard_i · (board T flange) = (cam T world) · (world T flange)_i, OpenCV's
        # A X = Z B with the board as its "world" and the flange as its "base".
        try:
            R_x, t_x, R_z, t_z = cv2.calibrateRobotWorldHandEye(R_bc, [t.reshape(3, 1) for t in t_bc], R_wf,
                                                                 [t.reshape(3, 1) for t in t_wf])
        except cv2.error as exc:
            raise CalibrationError(f"camera {name!r}: the hand-eye solve (OpenCV's calibrateRobotWorldHandEye) "
                                   f"failed ({_cv_reason(exc)}): {_DEGENERATE}") from None
        R_fb0, t_fb0 = R_x.T, -R_x.T @ t_x.reshape(3)  # board in the flange
        per_cam.append(dict(views=views, K=K, dist=dist.reshape(-1)[:4], rvec=_rvec(R_z), tvec=t_z.reshape(3),
                            mount=(R_fb0, t_fb0)))

    # The mount's starting guess: the nominal one (known to its tolerance); the hand-eye
    # estimates must agree with it, or the detections and the joint angles disagree.
    R_fb, t_fb = board.nominal_mount()
    for pc, name in zip(per_cam, names):
        dt = np.linalg.norm(pc["mount"][1] - t_fb) * 1e3
        if dt > 5 * options.mount_tolerance_mm + 10 or _angle_deg(pc["mount"][0], R_fb) > 5 * options.mount_tolerance_deg + 5:
            raise CalibrationError(
                f"camera {name!r}: the hand-eye solve puts the board {dt:.1f} mm and "
                f"{_angle_deg(pc['mount'][0], R_fb):.1f}° from its nominal mount, beyond the stated tolerance "
                f"({options.mount_tolerance_mm:g} mm, {options.mount_tolerance_deg:g}°): a degenerate pose set "
                "or boards that moved on the flange")

    def unpack(x):
        cams = [(x[14 * c:14 * c + 8], x[14 * c + 8:14 * c + 11], x[14 * c + 11:14 * c + 14]) for c in range(2)]
        return cams, _rot(x[28:31]), x[31:34]

    def residuals(x):
        cams, Rm, tm = unpack(x)
        out = []
        for c, (k, rv, tv) in enumerate(cams):
            for i in per_cam[c]["views"]:
                d = found[c][i]
                Rw, tw = flange[i]
                Pw = (obj[d.ids] @ Rm.T + tm) @ Rw.T + tw
                out.append((_project(Pw, rv, tv, k) - d.pixels).ravel())
        return np.concatenate(out)

    x0 = []
    for pc in per_cam:
        K = pc["K"]
        x0 += [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *pc["dist"], *pc["rvec"], *pc["tvec"]]
    x0 += [*_rvec(R_fb), *t_fb]
    sol = least_squares(residuals, np.array(x0, float), method="lm", x_scale="jac", xtol=1e-12, ftol=1e-12)
    if not sol.success or not np.all(np.isfinite(sol.x)):
        raise CalibrationError(f"the joint refinement did not converge ({sol.message})")
    r = sol.fun
    rms = float(np.sqrt(np.mean(r.reshape(-1, 2) ** 2) * 2))  # per corner: the norm's RMS
    if rms > MAX_RMS_PX:
        raise CalibrationError(f"the corners reproject at {rms:.2f} px RMS (limit {MAX_RMS_PX:g} px): the detections "
                               "do not fit one camera model and one board mount")
    J = sol.jac
    dof = max(len(r) - len(sol.x), 1)
    s2 = float(r @ r) / dof
    JTJ = J.T @ J
    try:
        cov = s2 * np.linalg.inv(JTJ)
    except np.linalg.LinAlgError:
        cov = None
    if cov is None or not np.all(np.isfinite(np.diag(cov))) or np.linalg.cond(JTJ) > 1e15:
        raise CalibrationError(f"the parameters are not all determined (singular normal equations): {_DEGENERATE}")
    cams, Rm, tm = unpack(sol.x)
    results = []
    for c, (name, (k, rv, tv)) in enumerate(zip(names, cams)):
        R_cw = _rot(rv)
        R = R_cw.T  # columns: the camera's axes in the world
        pos = -R_cw.T @ tv
        K = np.array([[k[0], 0.0, k[2]], [0.0, k[1], k[3]], [0.0, 0.0, 1.0]])
        pitch = scene.model_rig.cameras[c].pixel_size[0]  # the datasheet's, as the user has it
        cam = CameraSpec.from_intrinsics(name, K, (*k[4:8], 0.0), R, pos, (W, H), pitch)
        o = 14 * c
        sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        # position's σ: c = −R(r)ᵀ t, propagated through its Jacobian (finite differences)
        G = np.zeros((3, 6))
        for j in range(6):
            dx = np.zeros(6)
            dx[j] = 1e-7
            rv2, tv2 = rv + dx[:3], tv + dx[3:]
            G[:, j] = ((-_rot(rv2).T @ tv2) - pos) / 1e-7
        cov_pose = cov[o + 8:o + 14, o + 8:o + 14]
        sigma = {
            "focal_pct": float(100 * max(sig[o] / k[0], sig[o + 1] / k[1])),
            "principal_px": float(max(sig[o + 2], sig[o + 3])),
            "position_mm": float(1e3 * np.sqrt(np.trace(G @ cov_pose @ G.T))),
            "rotation_deg": float(np.degrees(np.sqrt(np.trace(cov[o + 8:o + 11, o + 8:o + 11])))),
        }
        for key, limit in MAX_SIGMA.items():
            if sigma[key] > limit:
                raise CalibrationError(
                    f"camera {name!r}'s {key.replace('_', ' ')} is determined only to ±{sigma[key]:.3g} (one σ; "
                    f"limit {limit:g}): {_DEGENERATE}")
        rc = [r_ for r_ in _camera_residuals(residuals, sol.x, per_cam, found, c)]
        n = sum(len(found[c][i].ids) for i in per_cam[c]["views"])
        results.append(CameraResult(camera=cam, views=len(per_cam[c]["views"]), corners=n,
                                    rms_px=float(np.sqrt(np.mean(np.square(rc)) * 2)), sigma=sigma))
    return (results[0], results[1]), (Rm, tm), rms


def _camera_residuals(residuals, x, per_cam, found, c: int) -> np.ndarray:
    """The residuals of camera ``c`` alone (they come first for camera 0, then camera 1)."""
    r = residuals(x)
    n0 = 2 * sum(len(found[0][i].ids) for i in per_cam[0]["views"])
    return r[:n0] if c == 0 else r[n0:]


def compare(result: CameraResult, true: CameraSpec, contour_points: np.ndarray) -> dict[str, Any]:
    """The model camera's errors against the true one: rotation [deg], position [mm], focal
    length [%], principal point [px], distortion, and where the model puts the contour against
    where it is (the largest pixel difference over its points: what the servo feels)."""
    m = result.camera
    return {
        "rotation_deg": _angle_deg(m.rotation, true.rotation),
        "position_mm": float(1e3 * np.linalg.norm(m.position - true.position)),
        "focal_pct": [float(100 * (m.fx / true.fx - 1)), float(100 * (m.fy / true.fy - 1))],
        "principal_px": [float(m.cx - true.cx), float(m.cy - true.cy)],
        "distortion": [float(a - b) for a, b in zip(m.distortion, true.distortion)],
        "contour_px": float(np.max(np.linalg.norm(m.project(contour_points) - true.project(contour_points), axis=1))),
    }


def calibrate(scene: Scene, options: CalibrationOptions | None = None, command: str = "") -> Calibration:
    """Choose the poses, capture, detect and solve (see the module's doc)."""
    options = CalibrationOptions() if options is None else options
    options.check()
    mount = true_mount(options)
    qs = choose_poses(scene, options)
    log.info("calibrate: %d board poses chosen; capturing both cameras", len(qs))
    flange, found, _ = capture(scene, qs, options, mount)
    cams, est_mount, rms = solve(scene, flange, found, options)
    pts = np.asarray(scene.contour.dense(1e-3))
    for res, true in zip(cams, scene.rig.cameras):
        res.error = compare(res, true, pts)
    mount_error = {"position_mm": float(1e3 * np.linalg.norm(est_mount[1] - mount[1])),
                   "rotation_deg": _angle_deg(est_mount[0], mount[0])}
    return Calibration(scene=scene.name, cameras=cams, mount=est_mount, mount_error=mount_error, rms_px=rms,
                       poses=len(qs), options=options, command=command)


def model_document(cal: Calibration) -> tuple[dict[str, Any], list[str], dict[str, str]]:
    """The model file's tables, header and comments."""
    from .camera_model import FORMAT, camera_table
    from .provenance import provenance

    o = cal.options
    data: dict[str, Any] = {
        "format": FORMAT,
        "calibration": {
            "scene": cal.scene,
            "board": o.board.describe(),
            "poses": cal.poses,
            "seed": o.seed,
            "mount_tolerance_mm": o.mount_tolerance_mm,
            "mount_tolerance_deg": o.mount_tolerance_deg,
            "rms_px": cal.rms_px,
            "estimated": "fx, fy, cx, cy, k1, k2, p1, p2 per camera (k3 held at 0), each camera's pose, the board's mount",
            "mount": {"rotation": [[float(v) for v in row] for row in cal.mount[0]],
                      "position_m": [float(v) for v in cal.mount[1]],
                      "error": cal.mount_error},
        },
        "camera": [],
    }
    for res in cal.cameras:
        t = camera_table(res.camera)
        t.update(views=res.views, corners=res.corners, rms_px=res.rms_px, sigma=res.sigma, error=res.error)
        data["camera"].append(t)
    data["provenance"] = {k: v for k, v in provenance(cal.command or "stereo-servo calibrate").items()
                          if k in ("command", "commit", "date")}
    header = [f"Camera model of scene {cal.scene!r}, from `{cal.command or 'stereo-servo calibrate'}`.",
              "Use it in a scene in place of [model_error]:   [model]  file = \"THIS_FILE.toml\"",
              "[[camera]] holds the model; [camera.sigma] each parameter's one-σ uncertainty; [camera.error] the",
              "model against the true rig (only a simulator can say): rotation [deg], position [mm], focal [%],",
              "principal point [px], distortion, and contour_px, the largest pixel error over the contour."]
    comments = {"camera.rotation": "columns: the camera's i (right), j (down), k (forward) in the world",
                "camera.position_m": "optical centre, robot base frame [m]",
                "camera.distortion": "OpenCV's [k1, k2, p1, p2, k3]",
                "calibration.mount": "the board's mount on the flange as estimated (board frame in the flange frame)"}
    return data, header, comments


def write_model(cal: Calibration, path: str | Path) -> Path:
    """Write the calibration as a model file (:mod:`stereo_servo.camera_model`), atomically."""
    from .camera_model import dumps_toml
    from .records import atomic_path

    data, header, comments = model_document(cal)
    text = dumps_toml(data, header, comments)
    path = Path(path)
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    return path
