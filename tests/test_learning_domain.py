"""Training and deployment images must come from the same kind of picture.

A policy trained on recordings sees at deployment what ``PolicyRunner`` makes of the live
cameras. Two things broke that once: the external camera of the recordings was somewhere else
than the deployment's (stale recordings of an older mock world: every rollout failed), and the
recordings only ever showed the human arm's red line while deployment shows the robot's.
"""

from __future__ import annotations

import logging
from types import SimpleNamespace

import numpy as np
import pytest

from core.camera import View
from core.robot import DEFAULT_TCP, Q_HOME
from learning import features
from learning.checkpoint import DataInfo
from learning.dataset import (
    VIEWS,
    ChunkDataset,
    DatasetError,
    alt_view,
    read_manifest,
    write_dataset,
)
from learning.deploy.session import CAMERA_TOLERANCE, camera_offset, check_camera
from learning.deploy.sources import DeployCalibration
from learning.normalization import DatasetStats, Normalizer
from learning.processing.frame import Scene, process_image, process_image_variants
from learning.processing.redline import RED
from learning.synthetic import synthetic_episode

K = np.array([[120.0, 0, 80], [0, 120.0, 60], [0, 0, 1]])


def look_at(eye, target) -> np.ndarray:
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = eye
    return T


def scene(actor: str) -> Scene:
    """The robot at Q_HOME at the world origin; the operator's wrist and head (no hand joints)."""
    wrist, head = np.eye(4), np.eye(4)
    wrist[:3, 3] = (0.35, -0.1, 0.25)
    head[:3, 3] = (-0.4, 0.0, 0.6)
    return Scene(np.eye(4), DEFAULT_TCP, Q_HOME, None, head, wrist, actor)


def test_robot_line_variant_is_what_deployment_draws() -> None:
    view = View(K, (120, 160), look_at((1.0, 0.8, 0.7), (0.1, 0.0, 0.2)))
    img = np.random.default_rng(0).integers(0, 200, (120, 160, 3), dtype=np.uint8)
    recorded = process_image_variants(img, view, scene("human"), (120, 160), None, None,
                                      ("human", "robot"))  # fmt: skip
    deployed = process_image(img, view, scene("robot"), (120, 160))
    assert np.array_equal(recorded["robot"].image, deployed.image)
    assert np.array_equal(recorded["human"].image, process_image(img, view, scene("human"),
                                                                 (120, 160)).image)  # fmt: skip
    # the two variants differ only by where the red line runs
    red = [np.all(recorded[a].image == RED, axis=-1) for a in ("human", "robot")]
    assert red[0].sum() > 20 and red[1].sum() > 20 and (red[0] != red[1]).sum() > 20


def test_dataset_samples_both_line_variants(tmp_path) -> None:
    ep = synthetic_episode("a_s0", steps=6, hw=(24, 32))
    alt = {alt_view(v): np.full_like(ep.images[v], 77) for v in VIEWS}
    T_base_cam = look_at((1.0, 0.8, 0.7), (0.1, 0.0, 0.2))
    ep = type(ep)(ep.episode_id, ep.task, ep.modality, ep.t_s, ep.steps, ep.step_valid,
                  {**ep.images, **alt}, T_base_cam)  # fmt: skip
    plain = synthetic_episode("b_s0", steps=6, hw=(24, 32), seed=3)
    write_dataset(tmp_path / "ds", [ep, plain], 10.0)
    ds = ChunkDataset(tmp_path / "ds", chunk_size=4, image_hw=(24, 32))
    assert len(ds) == 2 * 5 + 5  # both variants of the first episode, one of the second
    variants = [v for i, _, v in ds.index if i == 0]
    assert variants.count(True) == variants.count(False) == 5
    k = next(k for k, (i, t, v) in enumerate(ds.index) if i == 0 and v)
    assert abs(float(ds[k]["images"].mean()) - 77 / 255) < 0.02
    assert len(ChunkDataset(tmp_path / "ds", 4, (24, 32), robot_line=False)) == 10
    assert np.allclose(ds.T_base_cam, T_base_cam)
    assert read_manifest(tmp_path / "ds")["episodes"][1]["T_base_cam"] is None


def test_deployment_warns_when_the_camera_is_not_where_the_recordings_had_it(caplog) -> None:
    T_world_base = np.eye(4)
    T_world_base[:3, 3] = (0.1, 0.0, 0.0)
    T_world_cam = look_at((0.4, 0.78, 0.62), (-0.1, 0.0, 0.03))
    T_base_cam = np.linalg.inv(T_world_base) @ T_world_cam
    unit = Normalizer(np.zeros(16), np.ones(16))
    stats = DatasetStats(unit, unit)
    info = DataInfo(stats, 10.0, (120, 160), True, None, tuple(map(tuple, T_base_cam)))
    bundle = SimpleNamespace(data=info)
    same = DeployCalibration(T_world_base, T_world_cam)
    dist, ang = camera_offset(bundle, same)  # type: ignore[arg-type,misc]
    assert dist < 1e-9 and ang < 1e-4
    # the recordings' camera of the failed run: beside the operator instead of across the table
    moved = DeployCalibration(T_world_base, look_at((-0.21, -0.99, 0.69), (-0.1, 0.0, 0.03)))
    with caplog.at_level(logging.WARNING):
        dist, ang = check_camera(bundle, moved)  # type: ignore[arg-type,misc]
    assert dist > CAMERA_TOLERANCE[0] and ang > CAMERA_TOLERANCE[1]
    assert "unfamiliar viewpoint" in caplog.text
    no_pose = SimpleNamespace(data=DataInfo(stats, 10.0, (120, 160), True))
    assert camera_offset(no_pose, same) is None  # type: ignore[arg-type]


def _episode_with_base(T_world_base: np.ndarray, T_world_tcp: np.ndarray, T_world_cam):
    """What learning.processing.episode.step_vectors reads of an AlignedEpisode."""
    n = len(T_world_tcp)
    return SimpleNamespace(
        id="e",
        modality="robot",
        n_steps=n,
        q=np.zeros((n, 6)),
        gripper=np.linspace(1.0, 0.0, n),
        gripper_closed=np.arange(n) >= n // 2,
        T_world_base=np.repeat(T_world_base[None], n, 0),
        T_base_tcp=np.linalg.inv(T_world_base) @ T_world_tcp,
        T_world_cam=T_world_cam,
    )


def test_camera_frame_poses_do_not_depend_on_where_the_base_stood() -> None:
    """The robot is masked out of the images, so a policy cannot see its base: the same TCP
    path in the same camera must give the same pose vectors whatever the base pose was."""
    from learning.processing.episode import step_vectors

    rng = np.random.default_rng(4)
    T_world_tcp = np.repeat(np.eye(4)[None], 5, 0)
    T_world_tcp[:, :3, 3] = rng.uniform(-0.3, 0.3, (5, 3))
    cam = look_at((0.4, 0.78, 0.62), (-0.1, 0.0, 0.03))
    a = np.eye(4)
    b = np.eye(4)
    yaw = np.deg2rad(10.0)
    b[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    b[:3, 3] = (0.02, -0.02, 0.0)
    ca, _ = step_vectors(_episode_with_base(a, T_world_tcp, cam), "camera")  # type: ignore[arg-type]
    cb, _ = step_vectors(_episode_with_base(b, T_world_tcp, cam), "camera")  # type: ignore[arg-type]
    ba, _ = step_vectors(_episode_with_base(a, T_world_tcp, cam), "base")  # type: ignore[arg-type]
    bb, _ = step_vectors(_episode_with_base(b, T_world_tcp, cam), "base")  # type: ignore[arg-type]
    pose = slice(features.POS.start, features.ROT.stop)
    assert np.allclose(ca[:, pose], cb[:, pose])
    assert np.abs(ba[:, features.POS] - bb[:, features.POS]).max() > 0.02
    # and it is the TCP in the camera's optical frame
    want = np.linalg.inv(cam) @ T_world_tcp[2]
    assert np.allclose(features.pose_from_vector(ca[2]), want)
    # the gripper entry is the binary command (the recorded opening falls smoothly 1 -> 0)
    assert ca[:, features.GRIPPER].tolist() == [1.0, 1.0, 0.0, 0.0, 0.0]
    with pytest.raises(DatasetError, match="no external camera calibration"):
        step_vectors(_episode_with_base(a, T_world_tcp, None), "camera")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown pose frame"):
        step_vectors(_episode_with_base(a, T_world_tcp, cam), "world")  # type: ignore[arg-type]


def test_manifest_and_checkpoint_keep_the_pose_frame(tmp_path) -> None:
    ep = synthetic_episode("a_s0", steps=6, hw=(24, 32))
    with pytest.raises(DatasetError, match="no camera pose"):
        write_dataset(tmp_path / "c", [ep], 10.0, pose_frame="camera")
    ep = type(ep)(ep.episode_id, ep.task, ep.modality, ep.t_s, ep.steps, ep.step_valid,
                  ep.images, look_at((1.0, 0.8, 0.7), (0.1, 0.0, 0.2)))  # fmt: skip
    write_dataset(tmp_path / "c", [ep], 10.0, pose_frame="camera")
    assert ChunkDataset(tmp_path / "c", 4, (24, 32)).pose_frame == "camera"
    write_dataset(tmp_path / "b", [ep], 10.0)
    assert ChunkDataset(tmp_path / "b", 4, (24, 32)).pose_frame == "base"
    assert ChunkDataset(tmp_path / "b", 4, (24, 32)).gripper_feature == "command"
    path = tmp_path / "c" / "manifest.json"
    text = path.read_text()
    path.write_text(text.replace('"pose_frame": "camera"', '"pose_frame": "tool"'))
    with pytest.raises(DatasetError, match="pose_frame 'tool'"):
        read_manifest(tmp_path / "c")
    path.write_text(text.replace('"gripper": "command"', '"gripper": "force"'))
    with pytest.raises(DatasetError, match="gripper 'force'"):
        read_manifest(tmp_path / "c")
    # a dataset from before these keys: base-frame poses, recorded openings
    path.write_text(
        text.replace('"pose_frame": "camera",', "").replace('"gripper": "command",', "")
    )
    old = ChunkDataset(tmp_path / "c", 4, (24, 32))
    assert (old.pose_frame, old.gripper_feature) == ("base", "opening")


def test_deployed_gripper_state_is_the_command_in_force() -> None:
    """On a 4.5 cm block the mock gripper reads 0.69 while the demonstrator's hand read 0.40:
    a policy trained on commands is given the command, never the reading."""
    from learning.deploy.policy import gripper_state

    robot = SimpleNamespace(gripper=0.69, gripper_command=None)
    holding = SimpleNamespace(robot=robot, gripper_command=0.0)
    assert gripper_state(holding, "command") == 0.0  # type: ignore[arg-type]
    assert gripper_state(holding, "opening") == 0.69  # type: ignore[arg-type]
    # before the loop's first command: the robot's record of its command, else its reading
    before = SimpleNamespace(robot=robot, gripper_command=None)
    assert gripper_state(before, "command") == 1.0  # type: ignore[arg-type]
    robot.gripper_command = 0.0
    assert gripper_state(before, "command") == 0.0  # type: ignore[arg-type]


def test_relative_position_chunks_and_their_normalisation(tmp_path) -> None:
    eps = [synthetic_episode(f"e{i}_s0", steps=12, hw=(24, 32), seed=i) for i in range(3)]
    write_dataset(tmp_path / "ds", eps, 10.0)
    ab = ChunkDataset(tmp_path / "ds", 5, (24, 32))
    rel = ChunkDataset(tmp_path / "ds", 5, (24, 32), action_position="relative")
    # only the position dims' statistics change, to those of steps[t+k] - steps[t], 1 <= k <= 5
    offsets = np.concatenate(
        [e.steps[k:, features.POS] - e.steps[:-k, features.POS] for e in eps for k in range(1, 6)]
    )
    assert np.allclose(rel.stats.action.mean[features.POS], offsets.mean(0))
    assert np.allclose(rel.stats.action.std[features.POS], offsets.std(0))
    keep = np.ones(features.DIM, bool)
    keep[features.POS] = False
    assert np.allclose(rel.stats.action.mean[keep], ab.stats.action.mean[keep])
    assert np.allclose(rel.stats.state.mean, ab.stats.state.mean)
    k = next(k for k, (i, t, _) in enumerate(rel.index) if i == 1 and t == 9)  # pads at t+3..
    a = rel.stats.action.denormalize(rel[k]["actions"].numpy())
    steps = eps[1].steps
    want = features.relative_positions(
        np.concatenate([steps[10:], steps[-1:].repeat(3, 0)]), steps[9]
    )
    assert np.allclose(a, want, atol=1e-5) and rel[k]["is_pad"].tolist() == [0, 0, 1, 1, 1]
    assert np.allclose(features.absolute_positions(want, steps[9])[:2], steps[10:], atol=1e-9)
    with pytest.raises(DatasetError, match="action position"):
        ChunkDataset(tmp_path / "ds", 5, (24, 32), action_position="delta")


def test_deployed_relative_chunk_is_absolute_in_the_policy_frame() -> None:
    import torch

    from learning.act import ACT, preset
    from learning.deploy.policy import Observation, PolicyRunner, state_vector

    small = {"hidden_dim": 32, "dim_feedforward": 32, "backbone_width": 8, "dec_layers": 1}
    c = preset("cpu").replace(image_hw=(32, 32), chunk_size=3, enc_layers=1, **small)
    c = c.replace(action_position="relative")
    model = ACT(c)
    with torch.no_grad():  # predict the (normalised) zero chunk whatever the input
        model.action_head.weight.zero_()
        model.action_head.bias.zero_()
    mean, std = np.linspace(-1, 1, 16), np.full(16, 0.5)
    stats = DatasetStats(Normalizer(np.zeros(16), np.ones(16)), Normalizer(mean, std))
    info = DataInfo(stats, 10.0, (24, 32), True, None, None, "base", "command")
    bundle = SimpleNamespace(model=model, config=c, data=info)
    runner = PolicyRunner(bundle)  # type: ignore[arg-type]
    view = View(K, (120, 160), look_at((1.0, 0.8, 0.7), (0.1, 0.0, 0.2)))
    robot = SimpleNamespace(q=Q_HOME, T_base_tcp=np.eye(4), gripper=1.0, gripper_command=1.0)
    robot.T_base_tcp[:3, 3] = (0.3, -0.2, 0.4)
    img = np.zeros((120, 160, 3), np.uint8)
    obs = Observation(0, img, view, img, view, robot, np.eye(4), DEFAULT_TCP)  # type: ignore[arg-type]
    chunk = runner.predict(obs)
    pos = state_vector(robot, None, 1.0)[features.POS]  # type: ignore[arg-type]
    assert np.allclose(chunk[:, features.POS], pos + mean[features.POS])
    assert np.allclose(chunk[:, features.ROT], mean[features.ROT])  # the rest stays absolute
    absolute = SimpleNamespace(model=model, config=c.replace(action_position="absolute"))
    absolute.data = info
    got = PolicyRunner(absolute).predict(obs)  # type: ignore[arg-type]
    assert np.allclose(got[:, features.POS], mean[features.POS])


def test_deployment_commands_poses_by_default_since_joint_actions_hold_only_for_one_base() -> None:
    """``auto`` is pose: the same joints put the TCP elsewhere once the base moved (here by
    the mock world's per-episode jitter, 2 cm / 10 deg), and the policy cannot see the base."""
    from core.kinematics import fk
    from learning.deploy.session import action_space

    assert action_space("auto", True) == "pose"
    assert action_space("pose", True) == "pose"
    assert action_space("joint", True) == "joint"
    with pytest.raises(ValueError, match="without joint actions"):
        action_space("joint", False)
    with pytest.raises(ValueError, match="actions must be one of"):
        action_space("joints", True)
    q = np.asarray(Q_HOME, np.float64) + np.array([0.3, -0.4, 0.6, -0.5, 0.2, 0.0])
    yaw = np.deg2rad(10.0)
    moved = np.eye(4)
    moved[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    moved[:3, 3] = (0.02, -0.02, 0.0)
    tcp = fk(q)[:3, 3]
    assert np.linalg.norm((moved[:3, :3] @ tcp + moved[:3, 3]) - tcp) > 0.03


def test_a_hand_only_policy_never_sees_joints_and_starts_at_its_data_start_pose() -> None:
    """Hand-only data has no joints: training masks them to 0 in the state, so deployment
    does too (the arm's measured joints were inputs it never saw), and the arm starts by IK at
    the data's typical start TCP pose (it has no start configuration)."""
    import torch

    from core.kinematics import fk
    from learning.act import preset
    from learning.deploy.policy import Observation, PolicyRunner
    from learning.deploy.session import start_configuration

    seen: list[np.ndarray] = []

    class Model:
        config = preset("cpu").replace(chunk_size=2)

        def __call__(self, images: torch.Tensor, state: torch.Tensor) -> tuple[torch.Tensor]:
            seen.append(state[0].numpy().copy())
            return (torch.zeros(1, 2, 16),)

        def to(self, device: object) -> Model:
            return self

        def eval(self) -> Model:
            return self

    T_world_cam = look_at((1.0, 0.8, 0.7), (0.1, 0.0, 0.2))
    view = View(K, (120, 160), T_world_cam)
    q_data = np.asarray(Q_HOME, np.float64) + np.array([0.2, -0.3, 0.4, -0.2, 0.1, 0.3])
    T_cam_start = np.linalg.inv(T_world_cam) @ fk(q_data) @ DEFAULT_TCP  # base = world here
    unit = Normalizer(np.zeros(16), np.ones(16))
    stats = DatasetStats(unit, unit)
    robot = SimpleNamespace(q=Q_HOME, T_base_tcp=fk(np.asarray(Q_HOME)) @ DEFAULT_TCP,
                            gripper=1.0, gripper_command=1.0)  # fmt: skip
    img = np.zeros((120, 160, 3), np.uint8)
    obs = Observation(0, img, view, img, view, robot, np.eye(4), DEFAULT_TCP)  # type: ignore[arg-type]
    calib = DeployCalibration(np.eye(4), T_world_cam)
    start = tuple(tuple(float(v) for v in r) for r in T_cam_start)
    for joints in (True, False):
        info = DataInfo(stats, 10.0, (24, 32), joints, tuple(q_data) if joints else None, None,
                        "camera", "command", ("ext",), {}, start_pose=start)  # fmt: skip
        bundle = SimpleNamespace(model=Model(), config=Model.config, data=info)
        PolicyRunner(bundle).predict(obs)  # type: ignore[arg-type]
        q_state = seen[-1][features.Q]
        assert np.allclose(q_state, 0.0) != joints, q_state  # the measured q only with joints
        q0 = start_configuration(bundle, calib, np.asarray(Q_HOME))  # type: ignore[arg-type]
        assert q0 is not None
        got = fk(q0) @ DEFAULT_TCP
        assert np.allclose(got[:3, 3], (T_world_cam @ T_cam_start)[:3, 3], atol=1e-6)
        if joints:
            assert np.allclose(q0, q_data)  # the data's start configuration as it is
    far = np.array(T_cam_start)
    far[:3, 3] += np.linalg.inv(T_world_cam)[:3, :3] @ np.array([2.0, 0.0, 0.0])
    info = DataInfo(stats, 10.0, (24, 32), False, None, None, "camera", "command", ("ext",), {},
                    start_pose=tuple(tuple(float(v) for v in r) for r in far))  # fmt: skip
    bundle = SimpleNamespace(model=Model(), config=Model.config, data=info)
    with pytest.raises(ValueError, match=r"start pose .* has no IK solution"):
        start_configuration(bundle, calib, np.asarray(Q_HOME))  # type: ignore[arg-type]
    none = SimpleNamespace(data=DataInfo(stats, 10.0, (24, 32), False))
    assert start_configuration(none, calib, np.asarray(Q_HOME)) is None  # type: ignore[arg-type]
