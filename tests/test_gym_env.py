"""The Gymnasium environment: Gymnasium's own checker, and Chang's controller as a policy
reproducing ``run_episode`` bit for bit."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest

import stereo_servo.gym_env as gym_env
from stereo_servo import load_scene, run_episode
from stereo_servo.errors import StereoServoError
from stereo_servo.metrics import coverage
from stereo_servo.policies import ChangPolicy, ControllerPolicy

SHORT = ["episode.duration_s=3"]  # 90 steps: approaching and the first contact of the circle


def test_the_coverage_the_reward_counts_is_the_metrics_coverage():
    """The environment's incremental coverage (reward, termination) counts the bins
    ``stereo_servo.metrics.coverage`` counts, sample by sample, on a closed and an open contour."""
    rng = np.random.default_rng(3)
    for name in ("circle", "line"):
        contour = load_scene(name).contour
        s_true = np.cumsum(rng.uniform(-0.2e-3, 1.5e-3, 400)) % contour.length if contour.closed else \
            np.clip(np.cumsum(rng.uniform(-0.2e-3, 1.0e-3, 400)), 0, contour.length)
        tips = contour.point(s_true) + rng.normal(0, 0.3e-3, (400, 3))
        cov = gym_env._Coverage(contour, gym_env.COVERED_WITHIN_M)
        gained = sum(cov.add(p)[0] for p in tips)
        s, d = contour.nearest(tips)
        expected = coverage(contour, s, d, within_m=gym_env.COVERED_WITHIN_M)
        assert 0.05 < expected < 1.0  # a partial, gappy coverage: the test can tell the two apart
        assert cov.fraction == pytest.approx(expected, abs=1e-12)
        assert gained == pytest.approx(expected * contour.length, rel=1e-9)


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="observation"):
        gym_env.StereoServoEnv("circle", observation="depth")
    with pytest.raises(ValueError, match="pixels_scale"):
        gym_env.StereoServoEnv("circle", pixels_scale=0)
    env = gym_env.StereoServoEnv("circle")
    with pytest.raises(StereoServoError, match="reset"):
        env.step(np.zeros(3))


@pytest.mark.slow
def test_the_environment_passes_gymnasiums_checker():
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(gym_env.ENV_ID, scene="circle", overrides=SHORT).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    assert not [w for w in caught if "gymnasium" in str(w.filename)], [str(w.message) for w in caught]
    env.close()


@pytest.mark.slow
def test_chang_policy_through_the_environment_is_run_episode_bit_for_bit():
    env = gymnasium.make(gym_env.ENV_ID, scene="circle", overrides=SHORT)
    obs, info = env.reset()
    policy = ChangPolicy(env.unwrapped.scene)
    policy.reset(obs, info)
    steps, rewards = 0, []
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs, info))
        steps += 1
        rewards.append(reward)
        assert reward == pytest.approx(info["progress_mm"] - info["distance_mm"] / 30.0)
        if terminated or truncated:
            break
    assert truncated and not terminated and info["status"] == "timeout" and steps == 91
    assert rewards[0] < 0 < max(rewards)  # far from C at first; covering C once on it
    mine = env.unwrapped.result(policy.controller)
    ref = run_episode("circle", overrides=SHORT, video=False, figure=False)
    assert ref.status == mine.status == "timeout"
    for key in ("t", "q", "dq", "q_cmd", "tip", "y", "visible", "u", "distance", "tip_arc_deg"):
        assert np.array_equal(ref.log[key], mine.log[key], equal_nan=True), key
    timing = {"wall_s", "timing_ms", "realtime_factor", "roi"}
    assert {k: v for k, v in ref.metrics.items() if k not in timing} == \
        {k: v for k, v in mine.metrics.items() if k not in timing}
    assert ref.metrics["following_error_mm"] is not None  # it reached C: the comparison covers following
    env.close()


@pytest.mark.slow
def test_actions_are_clipped_to_the_box_and_non_finite_ones_refused():
    env = gym_env.StereoServoEnv("circle", overrides=SHORT)
    obs, info = env.reset(seed=1)
    assert env.observation_space.contains(obs) and info["status"] == "running"
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0, 0.0]))
    obs, reward, terminated, truncated, info = env.step(np.array([1.0, -1.0, 0.0]))  # 1 m/s: over v_max
    assert info["action_clipped"] and env.observation_space.contains(obs)
    assert np.array_equal(env.stages.recorder.log.arrays()["u"][0], [env.v_max, -env.v_max, 0.0])
    env.close()


@pytest.mark.slow
def test_pixel_observations_are_both_views_downscaled():
    env = gym_env.StereoServoEnv("circle", observation="pixels", overrides=SHORT, pixels_scale=0.125,
                                 render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    assert obs.shape == (2, 120, 160, 3) and obs.dtype == np.uint8 and env.observation_space.contains(obs)
    assert obs.std() > 5  # an image, not a blank
    policy = ControllerPolicy(env.scene)
    policy.reset(obs, info)  # started on the t = 0 contours, which every reset's info holds
    obs2, _, _, _, info2 = env.step(np.array([0.0, 0.0, 0.05]))
    assert not np.array_equal(obs, obs2)  # the arm moved in view
    assert env.render().shape == (120, 320, 3)
    with pytest.raises(StereoServoError, match="features"):
        policy(obs2, info2)  # a controller needs the measured tip, not pixels
    env.close()
