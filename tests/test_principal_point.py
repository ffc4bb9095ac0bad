"""An off-centre principal point renders where the package's pinhole model (camera.py) puts it.

MuJoCo 3.6 changed the vertical sign of a camera's ``principal``/``principalpixel`` (it fixed
swapped vertical frustum bounds, google-deepmind/mujoco#3150); world.add_camera converts
camera.py's (du, dv) offset, u right and v down, for MuJoCo >= 3.6 (pyproject.toml requires
more). On MuJoCo 3.5 the vertical error here is 2·30 px."""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from stereo_servo.camera import CameraSpec, StereoRig, look_at_rotation
from stereo_servo.world import add_camera

OFFSET = (40.0, -30.0)  # [px] right of and above the image centre
W, H = 320, 240
SPHERE_RADIUS = 0.006  # [m]
DEPTH = 0.5  # [m]


def centroid(mask: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean(), ys.mean()])


def offset_camera() -> CameraSpec:
    pos = np.array([0.0, 0.0, 0.3])
    return CameraSpec(
        name="cam",
        position=pos,
        rotation=look_at_rotation(pos, np.array([1.0, 0.2, 0.25])),  # a generic orientation
        focal_length=6e-3,
        sensor_size=(6.4e-3, 4.8e-3),  # 20 µm pixels, fx = fy = 300 px
        resolution=(W, H),
        principal_offset=OFFSET,
    )


def point_at_pixel(cam: CameraSpec, uv: tuple[float, float]) -> np.ndarray:
    """The 3-D point at depth DEPTH that cam's model projects onto ``uv``."""
    d = cam.ray(np.array(uv, float))
    return cam.position + d * DEPTH / (d @ cam.rotation[:, 2])


def render_sphere(cam: CameraSpec, point: np.ndarray) -> np.ndarray:
    spec = mujoco.MjSpec()
    spec.visual.global_.offwidth = W
    spec.visual.global_.offheight = H
    spec.visual.headlight.ambient = [0.0, 0.0, 0.0]
    spec.visual.headlight.diffuse = [0.0, 0.0, 0.0]
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]
    add_camera(spec.worldbody, cam)
    spec.add_material(name="bright", rgba=[1.0, 1.0, 1.0, 1.0], emission=1.0, specular=0.0)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[SPHERE_RADIUS, 0, 0], pos=point,
                            material="bright", contype=0, conaffinity=0)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with mujoco.Renderer(model, height=H, width=W) as r:
        r.update_scene(data, camera=cam.name)
        return r.render().copy()


@pytest.mark.parametrize("uv", [(60.0, 50.0), (250.0, 60.0), (159.5 + OFFSET[0], 119.5 + OFFSET[1]), (90.0, 200.0),
                                (280.0, 190.0)])
def test_sphere_renders_where_the_pinhole_model_projects_it(uv):
    cam = offset_camera()
    p = point_at_pixel(cam, uv)
    expected = cam.project(p)
    np.testing.assert_allclose(expected, uv, atol=1e-9)
    img = render_sphere(cam, p)
    mask = img.min(axis=2) > 128
    assert mask.sum() > 20, "sphere not visible"
    err = centroid(mask) - expected
    assert np.abs(err).max() < 0.5, f"rendered centroid off by {err.round(2)} px (MuJoCo {mujoco.__version__})"


def test_world_cameras_carry_the_principal_point():
    """The true rig's offsets reach the assembled world: the tip renders where camera.py projects it."""
    from stereo_servo.render import StereoRenderer
    from stereo_servo.scene import load_scene
    from stereo_servo.world import build_world

    scene = load_scene("line")
    rig = StereoRig(tuple(replace(c, principal_offset=OFFSET) for c in scene.rig.cameras))
    world = build_world(replace(scene, rig=rig))
    with StereoRenderer(world) as r:
        for cam, img in zip(rig.cameras, r.render()):
            mask = (img[..., 0] > 180) & (img[..., 1] < 90) & (img[..., 2] < 90)
            assert mask.sum() > 30
            err = centroid(mask) - cam.project(world.tip_position)
            assert np.abs(err).max() < 0.5, f"{cam.name}: tip centroid off by {err.round(2)} px"
