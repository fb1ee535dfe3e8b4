"""MockWorld: determinism, the scripted operator, renderers, success predicates, replay."""

from __future__ import annotations

import itertools
import threading

import cv2
import numpy as np
import pytest

from hal.mock import render_scene
from hal.mock.hand import pinch_pose
from hal.mock.replay import replay_human_episode
from hal.mock.tasks import success
from hal.mock.world import MockWorld, WorldConfig
from hal.types import HAND_JOINT_NAMES, Feedback, FeedbackState


def _run(world: MockWorld, limit_s: float = 60.0) -> list:
    samples, last = [], -1
    while not world.operator.done and world.t_ns * 1e-9 < limit_s:
        world.step(1 / 90)
        s = world.headset_sample()
        if s.seq != last:
            samples.append(s)
            last = s.seq
    return samples


@pytest.mark.parametrize("task", ["pickplace", "stack"])
def test_operator_completes_task_by_hand(task):
    world = MockWorld(WorldConfig(task=task, seed=3))
    samples = _run(world)
    assert world.operator.done and world.success()
    ys = [s.t_ns for s in samples if s.controller.y]
    xs = [s.t_ns for s in samples if s.controller.x]
    assert ys and xs and max(ys) < min(xs)
    dt = np.diff([s.t_ns for s in samples]) * 1e-9
    assert 1 / 90 - 0.002 < np.median(dt) < 1 / 72 + 0.002
    assert all(b.t_ns > a.t_ns for a, b in itertools.pairwise(samples))
    assert samples[0].hand_joints.shape == (len(HAND_JOINT_NAMES), 3)


def _wrist(world: MockWorld) -> np.ndarray:
    T = world.headset_sample().T_wrist
    assert T is not None  # the scripted hand is always tracked
    return T


def test_deterministic_per_seed_and_reset():
    a, b = MockWorld(WorldConfig(seed=7)), MockWorld(WorldConfig(seed=7))
    for w in (a, b):
        w.step(3.0)
    assert np.array_equal(_wrist(a), _wrist(b))
    assert np.array_equal(a.render_external().depth, b.render_external().depth)
    c = MockWorld(WorldConfig(seed=8))
    assert not np.allclose(a.T_world_base, c.T_world_base)
    a.reset(8)
    assert np.allclose(a.T_world_base, c.T_world_base)


def test_renders_have_the_right_shapes_and_content():
    world = MockWorld(WorldConfig(seed=1, show_robot=True))
    world.step(2.0)
    f = world.render_external()
    assert f.color.shape == (480, 640, 3) and f.depth.shape == (480, 640)
    valid = f.depth > 0
    assert 0.7 < valid.mean() < 0.995  # holes, but mostly valid
    z = f.depth[valid] * f.depth_scale
    assert z.min() >= 0.28 and z.max() <= 4.0
    ego = cv2.imdecode(np.frombuffer(world.render_egocentric().jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert ego is not None and ego.shape == (480, 640, 3)


def test_operator_realigns_to_held_pose():
    world = MockWorld(WorldConfig(seed=2))
    world.step(2.5)
    held = pinch_pose(_wrist(world))
    world.operator.on_feedback(Feedback(FeedbackState.INFEASIBLE))
    world.step(0.3)
    world.operator.on_feedback(Feedback(FeedbackState.AWAITING_REALIGN, held_T_track_tcp=held))
    world.step(2.0)
    now = pinch_pose(_wrist(world))
    assert np.linalg.norm(now[:3, 3] - held[:3, 3]) < 0.01
    assert world.operator.phase == "realign"  # waits for tracking
    world.operator.on_feedback(Feedback(FeedbackState.TRACKING))
    world.step(0.5)
    assert world.operator.phase != "realign"
    _run(world)
    assert world.success()


def test_success_predicate_on_recorded_dicts():
    world = MockWorld(WorldConfig(task="pickplace"))
    states = [s.to_dict() for s in world.object_states()]
    assert not success("pickplace", states)
    T = np.eye(4)
    T[:3, 3] = (-0.08, -0.18, 0.0)
    assert success("pickplace", [{"name": "block", "T_world": T.tolist()}])
    with pytest.raises(ValueError, match="missing object"):
        success("stack", states)


def test_realtime_mode_advances_with_wall_clock():
    world = MockWorld(WorldConfig(realtime=True))
    t0 = world.t_ns
    world.start()
    try:
        import time

        time.sleep(0.3)
    finally:
        world.stop()
    assert world.t_ns > t0
    with pytest.raises(RuntimeError, match="realtime=False"):
        MockWorld(WorldConfig()).start()


@pytest.mark.slow
@pytest.mark.parametrize("task", ["pickplace", "stack"])
def test_robot_replay_of_human_episodes(task):
    results = [replay_human_episode(seed, task) for seed in range(5)]
    assert sum(r.robot_success for r in results) >= 4, results


def _pinch_path(world: MockWorld) -> np.ndarray:
    out = []
    while not world.operator.done and world.t_ns * 1e-9 < 60:
        world.step(0.01)
        out.append(world.operator.T_world_pinch[:3, 3].copy())
    return np.array(out)


def test_operator_exercises_feasibility_when_asked():
    calm = _pinch_path(MockWorld(WorldConfig(seed=0, p_too_fast=0.0, p_too_low=0.0)))
    fast = _pinch_path(MockWorld(WorldConfig(seed=0, p_too_fast=1.0, p_too_low=0.0)))
    low = _pinch_path(MockWorld(WorldConfig(seed=0, p_too_fast=0.0, p_too_low=1.0)))
    speed = lambda p: np.linalg.norm(np.diff(p, axis=0), axis=1).max() / 0.01  # noqa: E731
    assert speed(calm) < 1.0 < speed(fast)
    assert calm[:, 2].min() > 0.02 > low[:, 2].min()


def test_clutter_and_colours_are_seeded():
    a = MockWorld(WorldConfig(seed=4, clutter=5, randomize_colors=True))
    b = MockWorld(WorldConfig(seed=4, clutter=5, randomize_colors=True))
    assert len(a.clutter) == 5
    assert [c.color for c in a.clutter] == [c.color for c in b.clutter]
    assert [o.color for o in a.objects] == [o.color for o in b.objects]
    plain = MockWorld(WorldConfig(seed=4))
    assert plain.render_external().color.mean() != a.render_external().color.mean()


@pytest.mark.parametrize("view", ["render_external", "render_egocentric"])
def test_render_does_not_hold_the_world_lock(view, monkeypatch):
    """While a frame is being ray cast in another thread, the world lock is free and step()
    advances the world; the frame carries the time of the snapshot it was rendered from."""
    world = MockWorld(WorldConfig(seed=5, show_robot=True))
    world.step(1.0)
    rendering, may_finish = threading.Event(), threading.Event()
    real_render = render_scene.render

    def gated_render(*args, **kwargs):
        rendering.set()
        may_finish.wait()
        return real_render(*args, **kwargs)

    monkeypatch.setattr(render_scene, "render", gated_render)
    out: list = []
    t_before = world.t_ns
    worker = threading.Thread(target=lambda: out.append(getattr(world, view)()))
    worker.start()
    try:
        assert rendering.wait(30.0)
        assert world.lock.acquire(blocking=False), "render holds the world lock"
        world.lock.release()
        world.step(0.1)
        sample = world.headset_sample()
        assert world.t_ns > t_before and sample.t_ns > t_before
    finally:
        may_finish.set()
        worker.join()
    assert out and out[0].t_ns == t_before


def test_a_motion_failing_again_and_again_bows_towards_the_body_only_once():
    # every retry starts at the held pose: bowing towards the body (away from the base) on each
    # one ratcheted the hand out to the robot's reach limit, where it failed for good (the stuck
    # episodes); the second try bows, later ones go straight on (all slower)
    world = MockWorld(WorldConfig(task="stack", seed=1001))
    world.step(2.5)
    op = world.operator
    move = op._current
    assert move is not None and move.label != "realign" and not move.exercise
    bulge0, speed0 = move.bulge.copy(), move.speed_factor
    for k in range(1, 6):
        op._current = move  # the same motion, resumed, fails again
        held = pinch_pose(_wrist(world))
        op.on_feedback(Feedback(FeedbackState.AWAITING_REALIGN, held_T_track_tcp=held))
        assert op.phase == "realign" and op._queue[0] is move and move.retries == k
        if k == 2:
            np.testing.assert_allclose(move.bulge, bulge0 + np.array([-0.04, 0.0, 0.0]))
    np.testing.assert_allclose(move.bulge, np.zeros(3))
    assert move.speed_factor == pytest.approx(0.6 * speed0)


def test_camera_and_headset_images_follow_a_world_restart():
    """A restarted world's clock starts again: the mock camera and headset must render the new
    set-up, not hand out the old one's last frame (in the console, which loops the world, the
    camera stayed on the first world's frame for as long as that world had run)."""
    from hal.mock.camera import MockCamera
    from hal.mock.headset import MockHeadset

    world = MockWorld(WorldConfig(seed=1, width=160, height=120))
    camera, headset = MockCamera(world=world), MockHeadset(world=world)
    camera.connect()
    headset.connect()
    for _ in range(40):
        world.step(0.05)
    before, ego_before = camera.read_latest(), headset.read_image()
    assert ego_before is not None
    world.reset(2)
    world.step(0.05)
    after, ego_after = camera.read_latest(), headset.read_image()
    assert ego_after is not None
    assert after.t_ns < before.t_ns and ego_after.t_ns < ego_before.t_ns  # the new clock's
    assert not np.array_equal(after.color, before.color)  # the new scene (seed 2)
