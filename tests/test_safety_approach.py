"""Slow approaches through the deployment gate (issue 14): the mock world's rendered depth, the real
EnvironmentUpdater and the real gate, commands interpolated in Cartesian space through IK at
25 Hz and the cloud rebuilt every 5 ticks, as the control loop does.

The dangerous case is the slow one: an approach of a few millimetres per cloud rebuild must not be
cut out of the cloud with the robot's own body. Every descent into the table or onto a box must be
refused before the commanded fingers are 1 cm deep; a grasp of the mock block and a normal
trajectory through free space must not be refused at all.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pytest

from core.environment import capsules_in_base
from core.geometry import point_segment_distance
from core.ik import ik_solutions
from core.robot import DEFAULT_TCP, GRIPPER, LINK_CAPSULES
from core.safety import SafetyConfig, SafetyDecision, SafetyGate, SafetyReason, finger_envelope
from hal.mock.camera import MockCamera
from hal.mock.geometry import rot_x
from hal.mock.objects import grasp_offsets
from hal.mock.operator_plan import R_NATURAL
from hal.mock.robot import MockRobot
from hal.mock.scene import Clutter
from hal.mock.tasks import TASK_OBJECTS
from hal.mock.world import MockWorld
from hal.mock.world_config import WorldConfig
from hal.types import RgbdFrame
from learning.deploy.policy import Observation
from learning.deploy.session import EnvironmentUpdater, make_gate
from learning.processing.views import view_from_intrinsics
from sessions.robot_environment import SceneMemory, holds_object, robot_environment

DT = 0.04  # 25 Hz
EVERY = 5  # cloud rebuilt every 5 ticks (make_loop's default)
SPEEDS = (0.01, 0.02, 0.05, 0.10)  # [m/s]
#: Capsules that lead a downward approach with the tool pointing down.
TOOL = [i for i, c in enumerate(LINK_CAPSULES) if c.name in ("gripper", "finger_left",
                                                               "finger_right")]  # fmt: skip
#: Tool pointing straight down in the base frame (the base stands level on the table).
R_DOWN = np.diag([1.0, -1.0, -1.0])
#: Lowest point of the fingers below the TCP [m].
TIP_BELOW_TCP = GRIPPER.body_length + GRIPPER.finger_length - GRIPPER.tcp_depth


@dataclass
class Rig:
    world: MockWorld
    robot: MockRobot
    camera: MockCamera
    gate: SafetyGate
    updater: EnvironmentUpdater
    tick: int = 0
    frame: RgbdFrame | None = None
    #: The external camera's pose the deployment believes (None: the true one).
    T_world_cam: np.ndarray | None = None

    def to_base(self, p_world: tuple[float, float, float]) -> np.ndarray:
        T = np.linalg.inv(self.world.T_world_base)
        return T[:3, :3] @ np.asarray(p_world, float) + T[:3, 3]

    def observe(self) -> Observation:
        """What HalSource reads: robot state and the newest depth frame (only on the ticks the
        updater rebuilds its cloud, to spare renders; the updater skips the others)."""
        state = self.robot.read_state()
        if self.tick % EVERY == 0 or self.frame is None:
            self.frame = self.camera.read_latest(1.0)
            depth: np.ndarray | None = self.frame.depth * self.frame.depth_scale
        else:
            depth = None
        f = self.frame
        T_world_cam = self.world.T_world_cam if self.T_world_cam is None else self.T_world_cam
        view = view_from_intrinsics(f.intrinsics, T_world_cam)
        return Observation(state.t_ns, f.color, view, f.color, view, state,
                           self.world.T_world_base, DEFAULT_TCP, depth)  # fmt: skip

    def place(self, T_base_tcp: np.ndarray) -> np.ndarray:
        """Put the arm at rest at a TCP pose (test set-up, no motion)."""
        q = ik_near(T_base_tcp, np.array([np.pi, -1.9, 1.9, -1.57, -1.57, 0.0]))
        sim = self.world.robot_sim
        sim.q, sim.q_target, sim.qd = q.copy(), q.copy(), np.zeros(6)
        return q


def ik_near(T_base_tcp: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    sols = ik_solutions(T_base_tcp, DEFAULT_TCP, q_ref=q_ref)
    assert len(sols), f"unreachable TCP {T_base_tcp[:3, 3]}"
    return np.asarray(sols[int(np.argmin(np.abs(sols - q_ref).max(axis=1)))])


def pose(p: np.ndarray, yaw: float = 0.0) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R_DOWN
    T[:3, 3] = p
    return T


def make_rig(box: tuple[float, float, float] | None = None, seed: int = 5,
             task: str = "pickplace") -> Rig:  # fmt: skip
    world = MockWorld(WorldConfig(task=task, seed=seed, mode="robot"))
    if box is not None:  # a box on the table, replacing the random clutter
        T = np.eye(4)
        T[:2, 3] = box[:2]
        world.clutter = [Clutter(T, (0.16, 0.16, box[2]), (150, 60, 60))]
    robot, camera = MockRobot(world=world), MockCamera(world=world)
    robot.connect()
    camera.connect()
    gate = make_gate(SafetyConfig(dt=DT))
    return Rig(world, robot, camera, gate, EnvironmentUpdater(gate, EVERY))


@dataclass(frozen=True)
class Outcome:
    """refusal: the first refused command (None: all passed); q: the last command checked."""

    refusal: SafetyDecision | None
    q: np.ndarray
    ticks: int


def follow(rig: Rig, path: list[np.ndarray], grip_at: dict[int, float] | None = None) -> Outcome:
    """Drive the arm along TCP poses (one per 25 Hz tick), each through IK (nearest the previous
    command) and the gate; a gripper command in ``grip_at`` (tick -> opening) is sent at its tick.
    The gate checks the fingers at the envelope of the gripper command that goes with the tick's
    q. Stops at the first refusal or protective stop, as the control loop does."""
    q = rig.robot.read_state().q
    grip = 1.0 if rig.robot.read_state().gripper > 0.5 else 0.0
    for k, T in enumerate(path):
        obs = rig.observe()
        if obs.robot.protective_stop:
            return Outcome(None, q, k)
        rig.updater(obs)
        q = ik_near(T, q)
        grip = grip_at[k] if grip_at and k in grip_at else grip
        age_s = (rig.world.t_ns - obs.robot.t_ns) / 1e9
        fingers = finger_envelope(obs.robot.gripper, grip >= 0.5, age_s, DT)
        d = rig.gate.check(q, obs.robot.q, obs.t_ns, fingers)
        if not d.ok:
            return Outcome(d, q, k)
        rig.robot.servo_j(q)
        if grip_at and k in grip_at:
            rig.robot.set_gripper(grip)
        rig.world.step(DT)
        rig.tick += 1
    return Outcome(None, q, len(path))


def descent(start: np.ndarray, depth_m: float, speed: float) -> list[np.ndarray]:
    """TCP poses descending straight down from ``start`` by ``depth_m`` at ``speed`` [m/s]."""
    n = int(np.ceil(depth_m / (speed * DT)))
    return [pose(start - np.array([0.0, 0.0, speed * DT * (k + 1)])) for k in range(n)]


def tool_bottom(q: np.ndarray) -> float:
    """Lowest point [m, base z] of the gripper body and fingers at q."""
    p0, p1, r = capsules_in_base(q)
    return float(np.min(np.minimum(p0[TOOL, 2], p1[TOOL, 2]) - r[TOOL]))


def approach(surface_z_world: float, xy_world: tuple[float, float], speed: float,
             box: bool) -> tuple[Outcome, float]:  # fmt: skip
    """A descent at ``speed`` from 4 cm above the surface to 2 cm into it; returns the outcome
    and the penetration [m] of the command that was refused (or of the last one)."""
    rig = make_rig((*xy_world, surface_z_world) if box else None)
    top = rig.to_base((*xy_world, surface_z_world))
    start = top + np.array([0.0, 0.0, 0.04 + TIP_BELOW_TCP])
    rig.place(pose(start))
    out = follow(rig, descent(start, 0.06, speed))
    return out, float(top[2] - tool_bottom(out.q))


@pytest.mark.parametrize("speed", SPEEDS)
def test_slow_descent_into_the_table_is_refused_before_1_cm(speed: float) -> None:
    out, pen = approach(0.0, (-0.10, -0.06), speed, box=False)
    assert out.refusal is not None, f"{speed * 100:.0f} cm/s: {pen * 1000:.0f} mm into the table"
    assert out.refusal.reason in (SafetyReason.TABLE, SafetyReason.ENVIRONMENT_COLLISION)
    assert pen < 0.01, f"{speed * 100:.0f} cm/s: refused only {pen * 1000:.1f} mm deep"
    assert out.refusal.detail


@pytest.mark.parametrize("speed", SPEEDS)
def test_slow_descent_onto_a_box_is_refused_before_1_cm(speed: float) -> None:
    out, pen = approach(0.07, (-0.12, 0.0), speed, box=True)
    assert out.refusal is not None, f"{speed * 100:.0f} cm/s: {pen * 1000:.0f} mm into the box"
    assert out.refusal.reason is SafetyReason.ENVIRONMENT_COLLISION, out.refusal
    assert pen < 0.01, f"{speed * 100:.0f} cm/s: refused only {pen * 1000:.1f} mm deep"


def line(a: np.ndarray, b: np.ndarray, speed: float, yaw: float,
         yaw_end: float | None = None) -> list[np.ndarray]:  # fmt: skip
    """TCP poses from a to b (base frame) at ``speed`` [m/s], the yaw turning to ``yaw_end``."""
    n = max(1, int(np.ceil(np.linalg.norm(b - a) / (speed * DT))))
    y1 = yaw if yaw_end is None else yaw_end
    return [pose(a + (b - a) * s, yaw + (y1 - yaw) * s) for s in (np.arange(n) + 1.0) / n]


def miscalibrated(T_world_cam: np.ndarray, offset_m: float, yaw_deg: float) -> np.ndarray:
    """The camera pose moved by ``offset_m`` along its x and y and turned ``yaw_deg`` about z."""
    c, s = np.cos(np.deg2rad(yaw_deg)), np.sin(np.deg2rad(yaw_deg))
    E = np.eye(4)
    E[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    E[:3, 3] = (offset_m, -offset_m, 0.0)
    return np.asarray(T_world_cam @ E)


@pytest.mark.parametrize("error", [(0.0, 0.0), (0.006, 0.5)], ids=["exact", "6mm-0.5deg"])
def test_grasping_and_carrying_the_block_is_not_refused(error: tuple[float, float]) -> None:
    rig = make_rig()
    rig.T_world_cam = miscalibrated(rig.world.T_world_cam, *error)
    T_block = rig.world.object_pose("block")
    T_base_block = np.linalg.inv(rig.world.T_world_base) @ T_block
    yaw_base = float(np.arctan2(T_base_block[1, 0], T_base_block[0, 0]))
    grasp = rig.to_base((*T_block[:2, 3], 0.65 * 0.11))
    above = grasp + np.array([0.0, 0.0, 0.10])
    rig.place(pose(above, yaw_base))
    hold = [pose(grasp, yaw_base)] * 30  # the gripper closes while the arm holds still
    path = line(above, grasp, 0.05, yaw_base) + hold
    close_at = len(path) - len(hold)
    lifted = grasp + np.array([0.0, 0.0, 0.10])
    aside = lifted + rig.to_base((0.0, -0.12, 0.0)) - rig.to_base((0.0, 0.0, 0.0))
    down = aside - np.array([0.0, 0.0, 0.10])
    path += line(grasp, lifted, 0.05, yaw_base) + line(lifted, aside, 0.10, yaw_base)
    path += line(aside, down, 0.03, yaw_base)
    out = follow(rig, path, {close_at: 0.0})
    assert out.refusal is None, f"refused at tick {out.ticks}/{len(path)}: {out.refusal}"
    assert out.ticks == len(path)
    state = rig.robot.read_state()
    assert state.gripper_object == "block"  # it was really held all the way
    assert not state.protective_stop


@pytest.mark.parametrize("error", [(0.0, 0.0), (0.006, 0.5)], ids=["exact", "6mm-0.5deg"])
def test_a_normal_trajectory_through_free_space_is_never_refused(
    error: tuple[float, float],
) -> None:
    """Also with a camera calibration a few millimetres off: the robot's own points it then
    leaves just outside the robot's image must not become obstacles."""
    rig = make_rig()
    rig.T_world_cam = miscalibrated(rig.world.T_world_cam, *error)
    a = rig.to_base((-0.05, -0.20, 0.20))
    b = rig.to_base((-0.15, 0.05, 0.12))
    c = rig.to_base((-0.08, 0.12, 0.25))
    rig.place(pose(a))
    path = line(a, b, 0.10, 0.0) + line(b, c, 0.08, 0.0, 0.6) + line(c, a, 0.05, 0.6, 0.0)
    out = follow(rig, path)
    assert out.refusal is None, f"refused at tick {out.ticks}/{len(path)}: {out.refusal}"
    assert out.ticks == len(path)


def test_the_robot_leaves_the_cloud_and_the_table_just_below_its_fingers_stays() -> None:
    """One frame, no memory: no point of the robot is left where it stands, and the table
    8-20 mm under the fingertips is still there (the old cut dropped everything within 3 cm
    of the robot's capsules)."""
    rig = make_rig()
    xy = rig.to_base((-0.10, -0.06, 0.0))
    q = rig.place(pose(np.array([xy[0], xy[1], TIP_BELOW_TCP + 0.008])))
    env = robot_environment(rig.observe(), SceneMemory())
    clearance, hit = env.query(q, 0.0)
    assert not hit, clearance
    p0, p1, r = capsules_in_base(q)
    gap = np.min([point_segment_distance(env.points, p0[i], p1[i]) - r[i] for i in TOOL], axis=0)
    below = env.points[(gap < 0.02) & (env.points[:, 2] < 0.005)]
    assert len(below) >= 3, f"only {len(below)} table points within 2 cm of the fingers"


def test_the_gripper_holds_an_object_only_when_closed_on_one() -> None:
    state = make_rig().robot.read_state()

    def at(opening: float, command: float | None) -> bool:
        return holds_object(dataclasses.replace(state, gripper=opening, gripper_command=command))

    assert at(0.53, 0.0) and at(0.53, None)
    assert not at(1.0, 0.0) and not at(0.0, 0.0) and not at(0.53, 1.0)


def rim_grasp(rig: Rig, bowl: str, tilt_deg: float = 10.0) -> np.ndarray:
    """T_base_tcp of the scripted operator's pinch on ``bowl``'s rim: the rim grasp whose closing
    axis is nearest the natural one, tilted about it (the hand's sideways tilt for a low rim)."""
    T_obj = rig.world.object_pose(bowl)
    G = max(grasp_offsets(TASK_OBJECTS["stack"][bowl][0]),
            key=lambda G: float((T_obj[:3, :3] @ G[:3, 0]) @ R_NATURAL[:, 0]))  # fmt: skip
    T = T_obj @ G
    T[:3, :3] = T[:3, :3] @ rot_x(np.deg2rad(tilt_deg))
    return np.asarray(np.linalg.inv(rig.world.T_world_base) @ T)


def moves(T0: np.ndarray, p1: np.ndarray, speed: float) -> list[np.ndarray]:
    """TCP poses from T0 to position p1 [m, base] at ``speed`` [m/s], orientation kept."""
    n = max(1, int(np.ceil(np.linalg.norm(p1 - T0[:3, 3]) / (speed * DT))))
    out = []
    for s in (np.arange(n) + 1.0) / n:
        T = T0.copy()
        T[:3, 3] = T0[:3, 3] + (p1 - T0[:3, 3]) * s
        out.append(T)
    return out


def lift_bowl(rig: Rig, bowl: str) -> tuple[list[np.ndarray], int, np.ndarray]:
    """Poses from 10 cm above ``bowl``'s rim grasp down to it, a hold while the gripper closes,
    and a 12 cm lift; the tick to close at and the lifted TCP pose."""
    G = rim_grasp(rig, bowl)
    above = G.copy()
    above[2, 3] += 0.10
    rig.place(above)
    path = moves(above, G[:3, 3], 0.05) + [G] * 30
    close_at = len(path) - 30
    lifted = G.copy()
    lifted[2, 3] += 0.12
    return path + moves(G, lifted[:3, 3], 0.05), close_at, lifted


@pytest.mark.parametrize("seed", [1, 2])
def test_carrying_a_bowl_by_its_rim_is_not_refused(seed: int) -> None:
    """The bowl hangs up to 13 cm beside the grip: the fixed held-object capsule (sized for the
    block) left its rim in the cloud and the carry was refused, a finger 0.6-2.3 mm "into" it
    (every stop of the stack policy, issue 18). The bowl is learned as held once seen to move."""
    rig = make_rig(seed=seed, task="stack")
    path, close_at, lifted = lift_bowl(rig, "bowl_left")
    T = rig.world.T_world_base
    mid = (np.linalg.inv(T) @ rig.world.object_pose("bowl_middle"))[:3, 3]
    src = (np.linalg.inv(T) @ rig.world.object_pose("bowl_left"))[:3, 3]
    over = mid + (lifted[:3, 3] - src) - np.array([0.0, 0.0, 0.02])
    T_over = lifted.copy()
    T_over[:3, 3] = over
    path += moves(lifted, over, 0.10) + moves(T_over, over - np.array([0.0, 0.0, 0.05]), 0.03)
    out = follow(rig, path, {close_at: 0.0})
    assert out.refusal is None, f"refused at tick {out.ticks}/{len(path)}: {out.refusal}"
    assert rig.robot.read_state().gripper_object == "bowl_left"  # held all the way
    memory = rig.updater.memory
    assert memory.held is not None and len(memory.held.voxels), "nothing learned as held"


@pytest.mark.parametrize("speed", [0.01, 0.03])
def test_a_box_beside_a_held_bowl_stays_an_obstacle(speed: float) -> None:
    """What is near the grip but does not move with it is no part of the held object: with the
    bowl lifted, a box put down under the outer finger (the bowl hangs on the other side) stops
    the finger's slow descent before it is 1 cm in, as a box does for an empty gripper."""
    rig = make_rig(seed=1, task="stack")
    path, close_at, lifted = lift_bowl(rig, "bowl_left")
    out = follow(rig, path, {close_at: 0.0})
    assert out.refusal is None, out.refusal
    held = rig.updater.memory.held
    assert held is not None and len(held.voxels)
    # the box: outside the closing axis' outer side, from 1.5 cm to 9.5 cm off the grip
    T_world_tcp = rig.world.T_world_base @ lifted
    x = T_world_tcp[:3, 0] * np.array([1.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    top = 0.05
    B = np.eye(4)
    B[:3, 0], B[:3, 1] = x, np.array([-x[1], x[0], 0.0])
    B[:2, 3] = T_world_tcp[:2, 3] + 0.055 * x[:2]
    rig.world.clutter = [Clutter(B, (0.08, 0.08, top), (150, 60, 60))]
    top_base = rig.to_base((float(B[0, 3]), float(B[1, 3]), top))[2]
    start = lifted[:3, 3] - np.array([0.0, 0.0, lifted[2, 3] - top_base - TIP_BELOW_TCP - 0.03])
    T_start = lifted.copy()
    T_start[:3, 3] = start
    out = follow(rig, moves(lifted, start, 0.05) + moves(T_start, start - [0.0, 0.0, 0.05], speed))
    pen = float(top_base - tool_bottom(out.q))
    assert out.refusal is not None, f"{speed * 100:.0f} cm/s: {pen * 1000:.0f} mm into the box"
    assert out.refusal.reason is SafetyReason.ENVIRONMENT_COLLISION, out.refusal
    assert pen < 0.01, f"{speed * 100:.0f} cm/s: refused only {pen * 1000:.1f} mm deep"
    assert rig.robot.read_state().gripper_object == "bowl_left"


def beside_a_box(gap_m: float) -> tuple[Rig, list[np.ndarray]]:
    """A box 7 cm high; the arm 8 cm above it with the closing axis pointing at its side, the
    TCP's axis ``gap_m`` [m] from that side, gripper closed on nothing (20 ticks to close); then a
    2 cm/s descent until the fingertips are 3 cm below the box's top (the body stays above it)."""
    rig = make_rig((-0.12, 0.0, 0.07))
    side = rig.to_base((-0.12, -0.08 - gap_m, 0.07))
    toward = rig.to_base((-0.12, 0.0, 0.07)) - rig.to_base((-0.12, -0.08, 0.07))
    yaw = float(np.arctan2(toward[1], toward[0]))
    above = side + np.array([0.0, 0.0, 0.08])
    bottom = side - np.array([0.0, 0.0, 0.03 - TIP_BELOW_TCP])
    rig.place(pose(above, yaw))
    return rig, [pose(above, yaw)] * 20 + line(above, bottom, 0.02, yaw) + [pose(bottom, yaw)] * 5


def test_a_closed_gripper_beside_a_box_is_not_refused_for_its_open_fingers() -> None:
    """The closed fingers 1.3 cm clear of the box's side; fully open ones would be 3 cm into it.
    The gate used to check the fingers fully open whatever the gripper did, and refused: the
    false stops of stack policies with the gripper closed beside a bowl (issue 18)."""
    rig, path = beside_a_box(0.035)
    out = follow(rig, path, {0: 0.0})
    assert out.refusal is None, f"refused at tick {out.ticks}/{len(path)}: {out.refusal}"
    assert rig.robot.read_state().gripper < 0.05  # closed all the way down


def test_opening_the_gripper_into_a_box_is_refused_before_the_fingers_move() -> None:
    """There, an open command is checked with the fingers fully open before it is sent."""
    rig, path = beside_a_box(0.035)
    out = follow(rig, [*path, path[-1]], {0: 0.0, len(path): 1.0})
    assert out.refusal is not None and out.ticks == len(path), out
    assert out.refusal.reason is SafetyReason.ENVIRONMENT_COLLISION, out.refusal
    assert "finger" in out.refusal.detail
    rig.world.step(0.5)
    assert rig.robot.read_state().gripper < 0.05  # the open command was never sent


def test_a_closed_gripper_descending_onto_the_box_is_still_refused() -> None:
    """The closed fingers over the box's edge (TCP 1 cm inside it) meet its top."""
    rig, path = beside_a_box(-0.01)
    out = follow(rig, path, {0: 0.0})
    assert out.refusal is not None, "the closed fingers went into the box"
    assert out.refusal.reason is SafetyReason.ENVIRONMENT_COLLISION, out.refusal
    top = rig.to_base((-0.12, 0.0, 0.07))[2]
    p0, p1, r = capsules_in_base(out.q, opening_m=0.0)
    fingers = [i for i, c in enumerate(LINK_CAPSULES) if c.name.startswith("finger_")]
    tips = float(np.min(np.minimum(p0[fingers, 2], p1[fingers, 2]) - r[fingers]))
    assert top - tips < 0.01, f"refused only {(top - tips) * 1000:.1f} mm deep"
