"""Vision on MuJoCo-rendered frames of the shipped scenes, against the true camera model, with
the colour masks cross-checked against MuJoCo's segmentation rendering (tests only)."""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2
import mujoco
import numpy as np
import pytest

from stereo_servo.ik import solve_tip_ik
from stereo_servo.render import StereoRenderer
from stereo_servo.robot import load_pinocchio_arm
from stereo_servo.scene import load_scene
from stereo_servo.vision import DEFAULT_VISION_CONFIG, TipTracker, colour_mask, extract_contour
from stereo_servo.world import build_world

from conftest import tip_poses_across_view
from test_vision import evaluate, seg_dist

from stereo_servo.robot import SCENES_DIR

SCENES = sorted(p.stem for p in SCENES_DIR.glob("*.toml"))  # every shipped scene


def _geom_mask(seg: np.ndarray, ids) -> np.ndarray:
    return np.isin(seg[..., 0], np.atleast_1d(ids)) & (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM))


@pytest.mark.parametrize("name", SCENES)
def test_contour_and_masks_on_rendered_scene(name):
    scene = load_scene(name)
    world = build_world(scene)
    with StereoRenderer(world) as r:  # the scene's setting: 4× multisample anti-aliasing
        images = r.render()
    with StereoRenderer(world, samples=0) as r:  # crisp: one colour per pixel, as segmentation
        crisp = r.render()
    with StereoRenderer(world, segmentation=True) as r:
        segs = r.render()
    pts = scene.contour.dense(2e-4)
    if scene.contour.closed:
        pts = np.vstack([pts, pts[:1]])
    band = np.ones((3, 3), np.uint8)
    for cam, img, sharp, seg in zip(scene.rig.cameras, images, crisp, segs):
        truth = _geom_mask(seg, world.contour_geoms)
        tip_truth = _geom_mask(seg, world.tip_geom)
        # Crisp frames: the colour masks are the segmentation, pixel for pixel; through a lens
        # the frame is a resampled render (bicubic) and the segmentation a looked-up one
        # (nearest): they may differ on the one-pixel boundary band only.
        for colour, gt in ((DEFAULT_VISION_CONFIG.contour, truth), (DEFAULT_VISION_CONFIG.tip, tip_truth)):
            diff = colour_mask(sharp, colour) != gt
            if cam.has_distortion:
                g = gt.astype(np.uint8)
                diff &= ~((cv2.dilate(g, band) > 0) & ~(cv2.erode(g, band) > 0))
            assert not diff.any(), cam.name
        # Anti-aliased frames: they differ only on the one-pixel boundary band.
        for colour, gt in ((DEFAULT_VISION_CONFIG.contour, truth), (DEFAULT_VISION_CONFIG.tip, tip_truth)):
            g = gt.astype(np.uint8)
            boundary = (cv2.dilate(g, band) > 0) & ~(cv2.erode(g, band) > 0)
            diff = colour_mask(img, colour) != gt
            assert not (diff & ~boundary).any(), cam.name
        uv = cam.project(pts)
        near = cv2.dilate(truth.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        iu = np.clip(np.round(uv).astype(int), 0, [img.shape[1] - 1, img.shape[0] - 1])
        visible = near[iu[:, 1], iu[:, 0]]
        obs = extract_contour(img, closed_hint=scene.contour.closed, camera=cam.name)
        _assert_on_truth(obs, cam, scene, uv, visible)
        # The error the vision states (vision.stated_noise_px, the pipeline's 1σ pooled over the
        # shipped scenes) holds within a quarter on every shipped image: measured 0.02–0.048 px rms.
        V = _inner_vertices(obs, scene)
        rms = float(np.sqrt(np.mean(seg_dist(V, uv) ** 2)))
        assert rms <= 1.25 * scene.config.vision.stated_noise_px, (cam.name, rms)


def _inner_vertices(obs, scene) -> np.ndarray:
    """The capture's vertices, an open contour's less a tube width at each end (its flat caps)."""
    V = obs.pieces[0].vertices
    if scene.contour.closed:
        return V
    s = np.r_[0, np.cumsum(np.linalg.norm(np.diff(V, axis=0), axis=1))]
    return V[(s > obs.width_px) & (s < s[-1] - obs.width_px)]


def _assert_on_truth(obs, cam, scene, uv, visible=None):
    """The capture lies within 0.5 px of the truth ``uv`` (the contour's projection) and
    covers 98% of it. An open contour's ends are judged on their own: within ±0.22 widths
    (the flat cap's reach, see ``vision_base.contour_end_cap_widths``) and 0.3 px of the true
    ends' projections."""
    V = obs.pieces[0].vertices if obs.pieces else np.zeros((0, 2))
    if not scene.contour.closed and len(obs.pieces) == 1:
        ends = cam.project(np.array([scene.contour.point(0.0), scene.contour.point(scene.contour.length)]))
        if np.linalg.norm(V[0] - ends[0]) > np.linalg.norm(V[0] - ends[1]):
            ends = ends[::-1]
        bound = 0.2165 * obs.width_px + 0.3
        assert np.linalg.norm(V[0] - ends[0]) <= bound and np.linalg.norm(V[-1] - ends[1]) <= bound, (cam.name, V[[0, -1]], ends)
        V = _inner_vertices(obs, scene)
    assert seg_dist(V, uv).max() <= 0.5, cam.name
    assert evaluate(obs, uv, visible)[1] >= 0.98, cam.name


def test_the_tube_faces_inward_and_its_caps_both_ways():
    """MuJoCo culls back faces. The walls face inward (a camera sees the far half only, so the
    near wall never hides the tip touching the curve) and the caps both ways: with one-sided
    caps, an open end facing away from a camera ended up to a cap's reach short of the
    curve's end (4.7 px after the old fixed trim)."""
    from stereo_servo.world import tube_mesh

    for closed in (False, True):
        t = np.linspace(0, 2 * np.pi, 600, endpoint=not closed)
        P = np.column_stack([0.05 * np.cos(t), 0.03 * np.sin(t), 0.01 * np.sin(3 * t)])
        V, F = tube_mesh(P, 0.002, closed)
        A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
        normal = np.cross(B - A, C - A)
        cap = np.isin(F, [len(V) - 2, len(V) - 1]).any(axis=1) if not closed else np.zeros(len(F), bool)
        centre = (A + B + C) / 3
        nearest = P[np.argmin(np.linalg.norm(centre[:, None] - P[None], axis=2), axis=1)]
        assert np.all(np.einsum("ij,ij->i", normal[~cap], (centre - nearest)[~cap]) < 0), closed
        if not closed:
            for end, inward in ((len(V) - 2, P[1] - P[0]), (len(V) - 1, P[-2] - P[-1])):
                side = np.sign(normal[cap & (F == end).any(axis=1)] @ inward)
                assert (side > 0).sum() == (side < 0).sum() > 0


@pytest.mark.parametrize("name", ["line", "circle_rotated"])
def test_tip_centre_on_rendered_poses(name):
    scene = load_scene(name)
    world = build_world(scene)
    trackers = [TipTracker(camera=c.name) for c in scene.rig.cameras]
    errors, poses = [], 0
    with StereoRenderer(world) as r:
        for _ in tip_poses_across_view(scene, world):
            poses += 1
            for cam, img, tr in zip(scene.rig.cameras, r.render(), trackers):
                obs = tr.update(img)
                if obs.partial:
                    continue
                assert obs.visible
                errors.append(np.linalg.norm(obs.center_px - cam.project(world.tip_position)))
    errors = np.array(errors)
    assert len(errors) >= 0.8 * 2 * poses
    assert np.median(errors) <= 0.2 and errors.max() <= 0.5, errors.round(3)


@pytest.mark.parametrize("name", ["circle", "helix_rotated"])
def test_tip_on_the_contour_with_pixel_noise(name):
    """The tip sitting on the contour (the tube passes through the sphere) in rendered frames
    with Gaussian noise σ = 3 grey levels: the tip is still measured within 0.5 px, and the
    contour extracted from such a frame still lies on the true curve where it is visible."""
    scene = load_scene(name)
    world = build_world(scene)
    arm = load_pinocchio_arm(robot=scene.robot)
    rng = np.random.default_rng(3)
    q = scene.initial_q
    errors, vertex_err = [], []
    with StereoRenderer(world) as r:
        for s in np.linspace(0.1, 0.9, 5) * scene.contour.length:
            q = solve_tip_ik(arm, scene.contour.point(s), tool_axis=scene.tool_axis, q0=q)
            world.set_q(q)
            for cam, img in zip(scene.rig.cameras, r.render()):
                noisy = np.clip(img + rng.normal(0.0, 3.0, img.shape), 0, 255).astype(np.uint8)
                obs = TipTracker(camera=cam.name).update(noisy)
                assert obs.visible, (name, s, cam.name)
                errors.append(np.linalg.norm(obs.center_px - cam.project(world.tip_position)))
                contour = extract_contour(noisy, closed_hint=scene.contour.closed, camera=cam.name)
                truth = cam.project(scene.contour.dense(2e-4))
                d, _ = evaluate(contour, truth)
                vertex_err.append(d)
    assert max(errors) <= 0.5, np.round(errors, 3)
    assert max(vertex_err) <= 0.5, np.round(vertex_err, 3)


@pytest.mark.parametrize("resolution", [(640, 480), (1280, 960)])
@pytest.mark.parametrize("name", SCENES)
def test_capture_is_one_whole_curve_at_both_resolutions(name, resolution):
    """With the arm clear of the views, each camera's t = 0 capture is one curve, closed like
    the contour, on the truth. At 1280×960 the tube is ~5 px wide, and the knot's shallow
    crossings are where a tracker that turns at every widening takes the other strand."""
    from stereo_servo.sensors import arm_clear

    scene = load_scene(name, [f"rig.resolution=[{resolution[0]},{resolution[1]}]"])
    world = build_world(scene)
    with arm_clear(world), StereoRenderer(world) as r:
        images = r.render()
    pts = scene.contour.dense(2e-4)
    if scene.contour.closed:
        pts = np.vstack([pts, pts[:1]])
    for cam, img in zip(scene.rig.cameras, images):
        obs = extract_contour(img, closed_hint=scene.contour.closed, camera=cam.name)
        assert [p.closed for p in obs.pieces] == [scene.contour.closed], (cam.name, [p.length for p in obs.pieces])
        _assert_on_truth(obs, cam, scene, cam.project(pts))
