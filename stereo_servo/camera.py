"""Pinhole stereo camera model: projection G, its Jacobian J, triangulation G⁻¹.

Conventions (OpenCV's, and the paper's Table 1):
- A camera frame has x (``i``) pointing right in the image, y (``j``) pointing down and
  z (``k``) along the optical axis, out of the camera.
- ``rotation`` is the 3×3 matrix whose *columns* are i, j, k expressed in the world frame,
  so a world point p has camera coordinates ``rotation.T @ (p - position)``.
- Pixel coordinates are (u, v) = (column, row) with the centre of pixel (0, 0) at (0, 0);
  row 0 is the top of the rendered image. A centred principal point is therefore
  ((W - 1) / 2, (H - 1) / 2).
- MuJoCo cameras look along −z with y up: their frame is this one times diag(1, −1, −1).

Everything is SI: positions in metres, focal length and sensor size in metres inside the
model (the scene file gives millimetres), image quantities in pixels.

This module imports numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .errors import ModelError

__all__ = [
    "CameraSpec",
    "StereoRig",
    "look_at_rotation",
    "rotation_about",
    "MUJOCO_FROM_OPENCV",
]

#: Camera frame flip between OpenCV (x right, y down, z forward) and MuJoCo/OpenGL
#: (x right, y up, looking along −z).
MUJOCO_FROM_OPENCV = np.diag([1.0, -1.0, -1.0])


def rotation_about(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rotation matrix about a unit ``axis`` by ``angle_rad`` (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    n = np.linalg.norm(a)
    if n == 0.0:
        raise ModelError("rotation axis must be non-zero")
    a = a / n
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle_rad) * K + (1.0 - np.cos(angle_rad)) * (K @ K)


def look_at_rotation(
    position: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)
) -> np.ndarray:
    """Camera rotation (columns i, j, k in world) looking from ``position`` at ``target``.

    ``up`` is the world direction that appears upwards in the image (−j).
    """
    k = np.asarray(target, float) - np.asarray(position, float)
    nk = np.linalg.norm(k)
    if nk == 0.0:
        raise ModelError("look_at target coincides with the camera position")
    k = k / nk
    up = np.asarray(up, float)
    i = np.cross(k, up)  # right = forward × up
    ni = np.linalg.norm(i)
    if ni < 1e-9:
        raise ModelError("look_at 'up' vector is parallel to the viewing direction")
    i = i / ni
    j = np.cross(k, i)
    return np.column_stack([i, j, k])


@dataclass(frozen=True)
class CameraSpec:
    """One calibrated pinhole camera (immutable; change it with ``dataclasses.replace``).

    Attributes:
        name: camera name (also the MuJoCo camera's name).
        position: optical centre in the world frame [m], shape (3,).
        rotation: columns are the camera's i (right), j (down), k (forward) axes in world.
        focal_length: focal length [m].
        sensor_size: (width, height) of the sensor [m].
        resolution: (width, height) of the image [px].
        principal_offset: principal point offset from the image centre [px], (du, dv).
        distortion: OpenCV's lens distortion [k1, k2, p1, p2, k3] (:mod:`stereo_servo.lens`);
            zeros: a pinhole.
    """

    name: str
    position: np.ndarray
    rotation: np.ndarray
    focal_length: float
    sensor_size: tuple[float, float]
    resolution: tuple[int, int]
    principal_offset: tuple[float, float] = (0.0, 0.0)
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        d = tuple(float(v) for v in np.asarray(self.distortion, float).reshape(-1))
        if len(d) != 5 or not all(np.isfinite(d)):
            raise ModelError(f"camera '{self.name}': distortion must be 5 finite numbers [k1, k2, p1, p2, k3]")
        object.__setattr__(self, "distortion", d)
        object.__setattr__(self, "position", np.asarray(self.position, dtype=float).reshape(3))
        R = np.asarray(self.rotation, dtype=float).reshape(3, 3)
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
            raise ModelError(f"camera '{self.name}': rotation is not a proper rotation matrix")
        object.__setattr__(self, "rotation", R)
        if self.focal_length <= 0:
            raise ModelError(f"camera '{self.name}': focal length must be > 0")
        if min(self.sensor_size) <= 0 or min(self.resolution) <= 0:
            raise ModelError(f"camera '{self.name}': sensor size and resolution must be > 0")

    @classmethod
    def from_intrinsics(cls, name: str, K: np.ndarray, distortion, rotation: np.ndarray, position: np.ndarray,
                        resolution: tuple[int, int], pixel_size: float) -> "CameraSpec":
        """A camera from its pixel intrinsics ``K`` (fx, fy, cx, cy) and pose, as a calibration
        gives it, on a sensor of ``pixel_size`` [m] (its pixel pitch along x, a datasheet value a
        calibration does not estimate; it converts image-plane lengths such as ε to pixels)."""
        K = np.asarray(K, float)
        W, H = int(resolution[0]), int(resolution[1])
        fx, fy = float(K[0, 0]), float(K[1, 1])
        if not (fx > 0 and fy > 0):
            raise ModelError(f"camera '{name}': fx and fy must be > 0, got {fx}, {fy}")
        if not pixel_size > 0:
            raise ModelError(f"camera '{name}': pixel size must be > 0, got {pixel_size}")
        pitch = float(pixel_size)
        return cls(name=name, position=position, rotation=rotation, focal_length=fx * pitch,
                   sensor_size=(W * pitch, H * pitch * fx / fy), resolution=(W, H),
                   principal_offset=(float(K[0, 2]) - (W - 1) / 2.0, float(K[1, 2]) - (H - 1) / 2.0),
                   distortion=tuple(distortion))

    # --- intrinsics -----------------------------------------------------------------
    @property
    def pixel_size(self) -> tuple[float, float]:
        """Size of one pixel on the sensor [m], (x, y)."""
        return (self.sensor_size[0] / self.resolution[0], self.sensor_size[1] / self.resolution[1])

    @property
    def fx(self) -> float:
        """Focal length in pixels along the image x axis."""
        return self.focal_length / self.pixel_size[0]

    @property
    def fy(self) -> float:
        """Focal length in pixels along the image y axis."""
        return self.focal_length / self.pixel_size[1]

    @property
    def cx(self) -> float:
        return (self.resolution[0] - 1) / 2.0 + self.principal_offset[0]

    @property
    def cy(self) -> float:
        return (self.resolution[1] - 1) / 2.0 + self.principal_offset[1]

    @property
    def K(self) -> np.ndarray:
        """3×3 intrinsic matrix (pixels)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def fovy_deg(self) -> float:
        """Vertical field of view [deg] (without principal-point offset)."""
        return float(np.degrees(2.0 * np.arctan(self.sensor_size[1] / (2.0 * self.focal_length))))

    # --- geometry -------------------------------------------------------------------
    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) → camera-frame points (..., 3)."""
        p = np.asarray(points, dtype=float)
        return (p - self.position) @ self.rotation

    @property
    def has_distortion(self) -> bool:
        return any(self.distortion)

    @property
    def pinhole(self) -> "CameraSpec":
        """This camera without its lens distortion."""
        return replace(self, distortion=(0.0, 0.0, 0.0, 0.0, 0.0)) if self.has_distortion else self

    def project(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) → pixels (..., 2), through the lens distortion. Points behind
        the camera give NaN-free but meaningless values; check :meth:`depth` where that matters."""
        pc = self.to_camera(points)
        z = pc[..., 2]
        if not self.has_distortion:
            return np.stack([self.fx * pc[..., 0] / z + self.cx, self.fy * pc[..., 1] / z + self.cy], axis=-1)
        from .lens import distort_normalized

        x, y = distort_normalized(pc[..., 0] / z, pc[..., 1] / z, self.distortion)
        return np.stack([self.fx * x + self.cx, self.fy * y + self.cy], axis=-1)

    def _lens_map(self, pixels: np.ndarray, mapping) -> np.ndarray:
        """``mapping`` (normalised (x, y), distortion → (x, y)) applied to pixels (..., 2)."""
        p = np.asarray(pixels, dtype=float)
        if not self.has_distortion:
            return p.copy()
        x, y = mapping((p[..., 0] - self.cx) / self.fx, (p[..., 1] - self.cy) / self.fy, self.distortion)
        return np.stack([self.fx * x + self.cx, self.fy * y + self.cy], axis=-1)

    def project_pinhole_pixel(self, pixels: np.ndarray) -> np.ndarray:
        """Pinhole pixels (..., 2) → the distorted pixels of the same rays (the inverse of
        :meth:`undistort`)."""
        from .lens import distort_normalized

        return self._lens_map(pixels, distort_normalized)

    def undistort(self, pixels: np.ndarray) -> np.ndarray:
        """Distorted pixels (..., 2) → the pinhole pixels of the same rays (a pinhole: as they are)."""
        from .lens import undistort_normalized

        return self._lens_map(pixels, undistort_normalized)

    def depth(self, points: np.ndarray) -> np.ndarray:
        """Depth along the optical axis [m] of world points (..., 3)."""
        return self.to_camera(points)[..., 2]

    def jacobian(self, point: np.ndarray) -> np.ndarray:
        """2×3 Jacobian of :meth:`project` with respect to the world point."""
        pc = self.to_camera(point)
        x, y, z = pc
        if z <= 0:
            raise ModelError(f"camera '{self.name}': point is not in front of the camera (depth {z:.4g} m)")
        if not self.has_distortion:
            Jc = np.array(
                [[self.fx / z, 0.0, -self.fx * x / z**2], [0.0, self.fy / z, -self.fy * y / z**2]]
            )
            return Jc @ self.rotation.T
        from .lens import distortion_jacobian

        Jn = np.array([[1.0 / z, 0.0, -x / z**2], [0.0, 1.0 / z, -y / z**2]])  # ∂(x/z, y/z)/∂p_cam
        Jn = distortion_jacobian(x / z, y / z, self.distortion) @ Jn
        return np.diag([self.fx, self.fy]) @ Jn @ self.rotation.T

    def ray(self, pixel: np.ndarray) -> np.ndarray:
        """Unit direction in world of the back-projected ray through ``pixel`` (u, v), (3,); or
        through each of ``pixel`` (n, 2) pixels, (n, 3)."""
        p = self.undistort(np.asarray(pixel, dtype=float))
        if p.ndim == 2:
            d = np.stack([(p[:, 0] - self.cx) / self.fx, (p[:, 1] - self.cy) / self.fy, np.ones(len(p))], axis=1)
            d = d @ self.rotation.T
            return d / np.linalg.norm(d, axis=1, keepdims=True)
        u, v = p
        d_cam = np.array([(u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0])
        d = self.rotation @ d_cam
        return d / np.linalg.norm(d)

    def in_view(self, points: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        """Boolean mask: in front of the camera and inside the image with ``margin_px``."""
        p = np.asarray(points, dtype=float)
        uv = self.project(p)
        W, H = self.resolution
        z = self.depth(p)
        return (
            (z > 0)
            & (uv[..., 0] >= margin_px - 0.5)
            & (uv[..., 0] <= W - 0.5 - margin_px)
            & (uv[..., 1] >= margin_px - 0.5)
            & (uv[..., 1] <= H - 0.5 - margin_px)
        )

    def with_errors(
        self,
        *,
        rotation_deg: float = 0.0,
        rotation_axis: np.ndarray = (0.0, 1.0, 0.0),
        position_m: np.ndarray = (0.0, 0.0, 0.0),
        focal_pct: float = 0.0,
        principal_px: tuple[float, float] = (0.0, 0.0),
        pinhole: bool = False,
    ) -> "CameraSpec":
        """A copy with calibration errors applied.

        ``rotation_axis`` is expressed in this camera's own frame (i, j, k); the default, the
        camera's j (image-down) axis, turns the camera left/right. ``position_m`` is a world
        offset [m]; ``focal_pct`` scales the focal length; ``principal_px`` shifts the
        principal point; ``pinhole`` drops the lens distortion (a model that ignores it).
        """
        R_err = rotation_about(self.rotation @ np.asarray(rotation_axis, float), np.radians(rotation_deg))
        return replace(
            self,
            position=self.position + np.asarray(position_m, float),
            rotation=R_err @ self.rotation,
            focal_length=self.focal_length * (1.0 + focal_pct / 100.0),
            principal_offset=(
                self.principal_offset[0] + principal_px[0],
                self.principal_offset[1] + principal_px[1],
            ),
            distortion=(0.0,) * 5 if pinhole else self.distortion,
        )


@dataclass(frozen=True)
class StereoRig:
    """Two cameras: the paper's G: R³ → R⁴ (pixels), J = ∂G/∂r and a left inverse G⁻¹."""

    cameras: tuple[CameraSpec, CameraSpec]
    names: tuple[str, str] = field(init=False)

    def __post_init__(self) -> None:
        if len(self.cameras) != 2:
            raise ModelError(f"a stereo rig needs exactly 2 cameras, got {len(self.cameras)}")
        object.__setattr__(self, "cameras", tuple(self.cameras))
        object.__setattr__(self, "names", (self.cameras[0].name, self.cameras[1].name))

    @property
    def baseline(self) -> float:
        """Distance between the optical centres [m]."""
        return float(np.linalg.norm(self.cameras[1].position - self.cameras[0].position))

    def project(self, point: np.ndarray) -> np.ndarray:
        """G(r): world point (3,) → [u1, v1, u2, v2] (pixels)."""
        return np.concatenate([c.project(point) for c in self.cameras])

    def jacobian(self, point: np.ndarray) -> np.ndarray:
        """J(r) = ∂G/∂r, 4×3 (pixels per metre)."""
        return np.vstack([c.jacobian(point) for c in self.cameras])

    def triangulate(self, y: np.ndarray) -> np.ndarray:
        """G⁻¹(y): least-squares intersection of the two back-projected rays.

        Returns the world point minimising the sum of squared distances to both rays (the
        midpoint of their common perpendicular). Raises :class:`ModelError` when the rays are
        parallel (the point is at infinity or on the baseline).
        """
        y = np.asarray(y, dtype=float).reshape(4)
        A = np.zeros((3, 3))
        b = np.zeros(3)
        for cam, uv in zip(self.cameras, (y[:2], y[2:])):
            d = cam.ray(uv)
            P = np.eye(3) - np.outer(d, d)
            A += P
            b += P @ cam.position
        if np.linalg.cond(A) > 1e12:
            raise ModelError("triangulation is singular: the two rays are parallel")
        return np.linalg.solve(A, b)

    def with_errors(self, errors: tuple[dict, dict]) -> "StereoRig":
        """A copy with per-camera calibration errors (keyword dicts for
        :meth:`CameraSpec.with_errors`)."""
        return StereoRig(tuple(c.with_errors(**e) for c, e in zip(self.cameras, errors)))
