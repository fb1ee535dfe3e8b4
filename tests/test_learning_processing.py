"""Processing: masks vs hand-made geometry, red-line endpoints, padding, shared normalisation."""

from __future__ import annotations

import numpy as np
import pytest

from core.camera import View, project, robot_mask
from core.kinematics import fk, joint_frames
from core.robot import DEFAULT_TCP, Q_HOME
from learning import features
from learning.dataset import ChunkDataset, DatasetError, chunk_at, read_stats, write_dataset
from learning.normalization import STD_FLOOR, Normalizer
from learning.processing.frame import Scene, process_image
from learning.processing.geometry import (
    human_red_line,
    robot_capsules,
    robot_red_line,
    shoulder_from_head,
)
from learning.processing.masks import GeometricSegmenter
from learning.processing.redline import RED
from learning.synthetic import synthetic_episode

K = np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]])
EYE_VIEW = View(K, (101, 101), np.eye(4))


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Optical frame (z forward, y down) at ``eye`` looking at ``target``, world z up."""
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = eye
    return T


def brute_force_mask(view: View, p0, p1, r: float) -> np.ndarray:
    """Pixel in mask iff some point of the densely sampled capsule axis is within r of its ray."""
    h, w = view.hw
    v, u = np.mgrid[0:h, 0:w]
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones((h, w))], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    pts = np.linspace(p0, p1, 2000)
    t = np.einsum("hwk,nk->hwn", d, pts)
    dist2 = (pts**2).sum(-1)[None, None] - t**2
    return dist2.min(-1) <= r * r + 1e-12


def test_capsule_mask_matches_geometry() -> None:
    p0, p1, r = np.array([-0.1, 0.0, 1.0]), np.array([0.1, 0.0, 1.0]), 0.05
    m = robot_mask(EYE_VIEW, [(p0, p1, r)])
    ref = brute_force_mask(EYE_VIEW, p0, p1, r)
    assert (m != ref).sum() <= 4  # boundary pixels only (sampling of the brute force)
    rows = np.flatnonzero(m[:, 50])
    half = 100 * r / np.sqrt(1 - r * r)  # silhouette of the cylinder part at z = 1
    assert rows.min() == pytest.approx(50 - half, abs=1) and rows.max() == pytest.approx(
        50 + half, abs=1
    )
    assert not m[50, 0] and not m[0, 50]


def test_robot_mask_covers_the_arm_and_red_line_endpoints() -> None:
    q = Q_HOME + np.array([0.3, 0.2, -0.3, 0.1, 0.2, 0.0])
    T_world_base = np.eye(4)
    tcp = fk(q, DEFAULT_TCP)[:3, 3]
    wrist1 = joint_frames(q)[3][:3, 3]
    ee, j, _ = robot_red_line(q, T_world_base, DEFAULT_TCP)
    assert np.allclose(ee, tcp) and np.allclose(j, wrist1)
    view = View(
        np.array([[150.0, 0, 80], [0, 150.0, 60], [0, 0, 1]]),
        (120, 160),
        look_at(np.array([1.2, -0.8, 0.6]), np.array([0.0, 0.0, 0.3])),
    )
    caps = robot_capsules(q, T_world_base)
    mask = robot_mask(view, caps)
    mids, front = project(view.K, view.to_cam(np.stack([0.5 * (a + b) for a, b, _ in caps])))
    assert front.all()
    for u, v in mids:  # every capsule's axis midpoint lies in the mask
        assert mask[round(v), round(u)]
    assert mask.mean() < 0.5
    uv, _ = project(view.K, view.to_cam(np.stack([tcp, wrist1])))
    img = np.full((120, 160, 3), 200, np.uint8)
    scene = Scene(T_world_base, DEFAULT_TCP, q, None, None, None, "robot")
    out = process_image(img, view, scene, (120, 160))
    for u, v in uv:
        assert tuple(out.image[round(v), round(u)]) == RED
    masked = out.image[mask]  # black, or the red line drawn over it (anti-aliased: (x, 0, 0))
    assert (masked[:, 1:] == 0).all() and (masked[:, 0] == 0).mean() > 0.5


def test_human_red_line_goes_from_wrist_to_the_shoulder_estimate() -> None:
    T_head = np.eye(4)
    T_head[:3, 3] = (0.0, 0.0, 1.6)
    yaw = np.pi / 2  # facing +y: the right shoulder is towards +x
    c, s = np.cos(yaw), np.sin(yaw)
    T_head[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    shoulder = shoulder_from_head(T_head)
    assert np.allclose(shoulder, [0.18, -0.05, 1.38])
    a, b, _ = human_red_line(np.array([0.4, 0.3, 1.0]), T_head)
    assert np.allclose(a, [0.4, 0.3, 1.0]) and np.allclose(b, shoulder)


def test_hand_segmenter_uses_depth_but_not_the_background() -> None:
    p0, p1, r = np.array([-0.1, 0.0, 0.8]), np.array([0.1, 0.0, 0.8]), 0.02
    depth = np.full((101, 101), 1.5)  # a wall behind
    true_r = 0.03  # the real hand is thicker than the tracked capsule
    real = brute_force_mask(EYE_VIEW, p0, p1, true_r)
    depth[real] = 0.8
    seg = GeometricSegmenter(margin=2.0, depth_tol=0.05)
    m = seg.hand_mask(np.zeros((101, 101, 3), np.uint8), depth, EYE_VIEW, [(p0, p1, r)])
    tight = brute_force_mask(EYE_VIEW, p0, p1, r)
    assert m[tight].all() and m[real].mean() > 0.95
    assert not m[~real].any()


def test_chunks_are_padded_with_is_pad() -> None:
    steps = np.arange(5, dtype=float)[:, None].repeat(3, 1)
    a, pad = chunk_at(steps, 2, 4)
    assert a[:, 0].tolist() == [3, 4, 4, 4] and pad.tolist() == [False, False, True, True]
    a, pad = chunk_at(steps, 4, 2)
    assert a[:, 0].tolist() == [4, 4] and pad.all()


def test_normalisation_is_shared_and_masks_missing_dims(tmp_path) -> None:
    robot = synthetic_episode("r", steps=20, seed=1)
    hand = synthetic_episode("h", steps=20, seed=2, hand_only=True)
    stats = write_dataset(tmp_path / "ds", [robot, hand], 10.0)
    q_ref = Normalizer.fit([robot.steps])  # joints only from the robot episode
    assert np.allclose(stats.state.mean[features.Q], q_ref.mean[features.Q])
    both = np.concatenate([robot.steps, hand.steps])
    assert np.allclose(stats.state.mean[features.POS], both[:, features.POS].mean(0))
    assert np.all(stats.state.std >= STD_FLOOR)
    assert np.allclose(read_stats(tmp_path / "ds").action.std, stats.action.std)
    ds = ChunkDataset(tmp_path / "ds", chunk_size=8, image_hw=(24, 32))
    item_r, item_h = ds[0], ds[len(ds) - 1]
    assert item_r["action_valid"].all() and not item_h["action_valid"][features.Q].any()
    assert (item_h["state"][features.Q] == 0).all() and (
        item_h["actions"][:, features.Q] == 0
    ).all()
    expect = stats.action.normalize(robot.steps[1:9])
    assert np.allclose(item_r["actions"].numpy(), expect, atol=1e-5)
    assert item_r["images"].shape == (2, 3, 24, 32)


def test_dataset_errors_name_the_problem(tmp_path) -> None:
    with pytest.raises(DatasetError, match="no manifest"):
        ChunkDataset(tmp_path, 4, (24, 32))
    ep = synthetic_episode("x", steps=5)
    with pytest.raises(DatasetError, match="missing image stream"):
        type(ep)(
            ep.episode_id,
            ep.task,
            ep.modality,
            ep.t_s,
            ep.steps,
            ep.step_valid,
            {"ext": ep.images["ext"]},
        )
    bad = ep.steps.copy()
    bad[2, 3] = np.nan
    with pytest.raises(DatasetError, match="NaN"):
        type(ep)(ep.episode_id, ep.task, ep.modality, ep.t_s, bad, ep.step_valid, ep.images)


def test_segments_split_at_ik_solution_switches() -> None:
    from learning.processing.episode import split_at_jumps

    t = np.arange(10) * 0.1
    q = np.zeros((10, 6))
    q[:, 0] = np.linspace(0, 0.9, 10)  # 1 rad/s: motion
    q[6:, 1] += 2.5  # 25 rad/s between steps 5 and 6: a branch switch
    assert split_at_jumps([(0, 10)], q, t) == [(0, 6), (6, 10)]
    assert split_at_jumps([(0, 4), (4, 10)], q, t) == [(0, 4), (4, 6), (6, 10)]
    assert split_at_jumps([(0, 10)], np.full((10, 6), np.nan), t) == [(0, 10)]


def test_start_configuration_comes_from_recording_starts(tmp_path) -> None:
    a = synthetic_episode("a_s0", steps=10, seed=1)
    b = synthetic_episode("b_s0", steps=10, seed=1)
    late = synthetic_episode("a_s1", steps=10, seed=5)
    late = type(late)(
        late.episode_id,
        late.task,
        late.modality,
        late.t_s + 3.0,
        late.steps,
        late.step_valid,
        late.images,
    )  # a segment after a pause
    write_dataset(tmp_path / "ds", [a, late, b], 10.0)
    ds = ChunkDataset(tmp_path / "ds", chunk_size=4, image_hw=(24, 32))
    assert np.allclose(ds.start_q, a.steps[0, features.Q])


def test_no_pair_spans_a_missed_grid_step(tmp_path) -> None:
    """Processing builds its episodes from the aligned segments, which a missed grid step
    splits: no observation or action chunk reaches across one (issue 14)."""
    from test_sessions_align import LATE_AND_MISSED, record_late_and_missed

    from learning.processing.episode import process_episode
    from sessions.align import GRID, read_aligned
    from sessions.store import EpisodeStore

    with EpisodeStore(tmp_path) as store:
        rec = record_late_and_missed(store)
    ep = read_aligned(tmp_path / rec.file)
    out = process_episode(ep, (24, 32))
    step_of = {round(t, 6): k for t, (k, _) in zip(ep.t_s.tolist(), LATE_AND_MISSED, strict=True)}
    for e in out:  # the unit chunks are cut from (chunk_at pads at its end, never leaves it)
        steps = [step_of[round(t, 6)] for t in e.t_s.tolist()]
        assert steps == list(range(steps[0], steps[0] + len(steps)))  # consecutive grid steps
    assert [len(e.t_s) for e in out] == [6, 8, 3]
    assert [g.start for g in ep.gaps if g.stream == GRID] == [6, 14]
