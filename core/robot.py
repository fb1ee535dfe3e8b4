"""UR3e nominal parameters (controller base frame, standard DH), limits, gripper, collision shapes.

The controller's base frame is the frame ur_rtde reports TCP poses in (ROS ``base_link`` is this
frame rotated by pi about z). ``tool0`` is the flange frame (DH frame 6).

Standard DH: frame i = frame i-1 · Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i), so the body moved by joint i
is rigid in DH frame i. Its segment from the previous joint origin is the "L" from
``(-a_i, -d_i sin alpha_i, -d_i cos alpha_i)`` through ``(-a_i, 0, 0)`` to the origin of frame i;
the capsules below are laid along those segments.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from core.poses import FloatArray, as_pose, translation

if TYPE_CHECKING:
    import pinocchio

#: Standard DH parameters of the UR3e [m, rad]: T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i).
DH_D = np.array([0.15185, 0.0, 0.0, 0.13105, 0.08535, 0.0921])
DH_A = np.array([0.0, -0.24355, -0.2132, 0.0, 0.0, 0.0])
DH_ALPHA = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])

JOINT_NAMES = (
    "shoulder_pan",
    "shoulder_lift",
    "elbow",
    "wrist_1",
    "wrist_2",
    "wrist_3",
)

#: Joint position limits [rad]: +-360 deg on every joint, the elbow usable +-180 deg.
Q_MIN = np.deg2rad(np.array([-360.0, -360.0, -180.0, -360.0, -360.0, -360.0]))
Q_MAX = -Q_MIN

#: Joint speed limits [rad/s]: 180 deg/s base/shoulder/elbow, 360 deg/s wrists.
QD_MAX = np.deg2rad(np.array([180.0, 180.0, 180.0, 360.0, 360.0, 360.0]))

#: Joint acceleration limits used for motion (UR default tool acceleration class) [rad/s^2].
QDD_MAX = np.deg2rad(np.array([800.0, 800.0, 800.0, 1600.0, 1600.0, 1600.0]))

#: Home configuration [rad]: arm up and folded, tool pointing down.
Q_HOME = np.array([0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])

#: Link masses [kg] from the UR3e data sheet; only used to give the pinocchio model valid inertias.
LINK_MASSES = (1.98, 3.4445, 1.437, 0.871, 0.805, 0.261)


@dataclass(frozen=True)
class GripperSpec:
    """A parallel two-finger gripper (Robotiq 2F-85 class), all lengths [m] along ``tool0`` z.

    stroke: finger opening from closed to fully open; body_length: flange to finger roots;
    finger_length: finger root to fingertip; tcp_depth: flange to the grasp centre between the
    finger pads; grasp_zone_radius: sphere around the TCP where depth points belong to the
    grasped object and are ignored by environment collision; full_stroke_s: the fastest the
    fingers go from closed to fully open [s] (a 2F-85 at its top 150 mm/s: 0.57 s).
    """

    stroke: float = 0.085
    body_length: float = 0.105
    body_radius: float = 0.045
    finger_length: float = 0.055
    finger_radius: float = 0.011
    tcp_depth: float = 0.150
    grasp_zone_radius: float = 0.05
    full_stroke_s: float = 0.5


GRIPPER = GripperSpec()

#: TCP in ``tool0``: on the flange axis at the fingertip grasp centre, same orientation as tool0.
DEFAULT_TCP = translation(0.0, 0.0, GRIPPER.tcp_depth)
DEFAULT_TCP.setflags(write=False)


@dataclass(frozen=True)
class Capsule:
    """A collision capsule: segment p0-p1 [m] in DH frame ``frame`` (0 = base ... 6 = tool0)."""

    name: str
    frame: int
    p0: tuple[float, float, float]
    p1: tuple[float, float, float]
    radius: float


def _gripper_capsules(spec: GripperSpec) -> tuple[Capsule, ...]:
    # The fingers are placed at full opening: conservative for every opening, and the grasped
    # object between them is handled by the grasp-zone exclusion, not by moving the fingers.
    x = spec.stroke / 2 + spec.finger_radius
    z0, z1 = spec.body_length, spec.body_length + spec.finger_length - spec.finger_radius
    return (
        Capsule("gripper", 6, (0.0, 0.0, spec.body_radius - 0.005),
                (0.0, 0.0, spec.body_length - spec.body_radius), spec.body_radius),
        Capsule("finger_left", 6, (x, 0.0, z0), (x, 0.0, z1), spec.finger_radius),
        Capsule("finger_right", 6, (-x, 0.0, z0), (-x, 0.0, z1), spec.finger_radius),
    )


#: Collision capsules of the arm (radii fitted to UR3 collision meshes) and the gripper.
LINK_CAPSULES: tuple[Capsule, ...] = (
    # Base housing z 0-0.086: the segment stops low so the capsule's cap does not reach the
    # upper arm at the shoulder; the shoulder capsule covers the rest of the housing.
    Capsule("base", 0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.03), 0.065),
    Capsule("shoulder", 1, (0.0, -(DH_D[0] - 0.086), 0.0), (0.0, 0.0, 0.0), 0.07),
    Capsule("upper_arm", 2, (-DH_A[1], 0.0, 0.0), (0.0, 0.0, 0.0), 0.048),
    Capsule("forearm", 3, (-DH_A[2], 0.0, 0.0), (0.0, 0.0, 0.0), 0.037),
    Capsule("wrist_1", 4, (0.0, -DH_D[3], 0.0), (0.0, 0.0, 0.0), 0.052),
    Capsule("wrist_2", 5, (0.0, DH_D[4], 0.0), (0.0, 0.0, 0.0), 0.053),
    Capsule("wrist_3", 6, (0.0, 0.0, -DH_D[5]), (0.0, 0.0, 0.0), 0.036),
    *_gripper_capsules(GRIPPER),
)

#: Capsule pairs checked for self-collision. Excluded: pairs on the same or adjacent links, and
#: pairs whose capsules touch in every configuration because they meet at a shared joint
#: (wrist_1/wrist_3 around joint 5: found by sampling 20k configurations; the test
#: tests/test_core_collision.py checks it).
_LINK_OF = {"base": 0, "shoulder": 1, "upper_arm": 2, "forearm": 3, "wrist_1": 4,
            "wrist_2": 5, "wrist_3": 6, "gripper": 7, "finger_left": 7, "finger_right": 7}
_ALWAYS_TOUCHING = frozenset({frozenset({"wrist_1", "wrist_3"})})
SELF_COLLISION_PAIRS: tuple[tuple[int, int], ...] = tuple(
    (i, j)
    for i in range(len(LINK_CAPSULES))
    for j in range(i + 1, len(LINK_CAPSULES))
    if abs(_LINK_OF[LINK_CAPSULES[i].name] - _LINK_OF[LINK_CAPSULES[j].name]) > 1
    and frozenset({LINK_CAPSULES[i].name, LINK_CAPSULES[j].name}) not in _ALWAYS_TOUCHING
)


def dh_fixed(i: int) -> FloatArray:
    """The q-independent part Tz(d_i) Tx(a_i) Rx(alpha_i) of DH link i (0-based), 4x4."""
    ca, sa = np.cos(DH_ALPHA[i]), np.sin(DH_ALPHA[i])
    return np.array(
        [[1.0, 0.0, 0.0, DH_A[i]], [0.0, ca, -sa, 0.0], [0.0, sa, ca, DH_D[i]], [0, 0, 0, 1.0]]
    )


def capsule_local_pose(c: Capsule) -> FloatArray:
    """Pose in DH frame ``c.frame`` of a z-aligned capsule centred on the segment midpoint."""
    p0, p1 = np.asarray(c.p0), np.asarray(c.p1)
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    T = translation(*((p0 + p1) / 2))
    if length > 0.0:
        z = axis / length
        helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(helper, z)
        x /= np.linalg.norm(x)
        T[:3, :3] = np.column_stack((x, np.cross(z, x), z))
    return T


def build_pin_model(
    tcp: FloatArray | None = None,
) -> tuple[pinocchio.Model, pinocchio.GeometryModel]:
    """UR3e as a pinocchio model plus a coal capsule geometry model, built from the DH table.

    Pinocchio joint i (1-based) rotates about z of DH frame i-1, so its joint frame equals
    DH frame i-1 rotated by q_i; DH frame i is that joint frame times :func:`dh_fixed`.
    Frames ``tool0`` (flange) and ``tcp`` (``tcp`` in tool0, default :data:`DEFAULT_TCP`) are added.
    Position limits :data:`Q_MIN`/:data:`Q_MAX` [rad], velocity limits :data:`QD_MAX` [rad/s].
    """
    import coal
    import pinocchio as pin

    T_tool0_tcp = DEFAULT_TCP if tcp is None else as_pose(tcp, "tcp")
    model = pin.Model()
    model.name = "ur3e"
    parent = 0
    for i in range(6):
        placement = np.eye(4) if i == 0 else dh_fixed(i - 1)
        parent = model.addJoint(
            parent, pin.JointModelRZ(), pin.SE3(placement), f"{JOINT_NAMES[i]}_joint",
            np.full(1, 330.0 if i < 3 else 54.0), np.full(1, QD_MAX[i]),
            np.full(1, Q_MIN[i]), np.full(1, Q_MAX[i]),
        )
        # A cylinder along the link with the data-sheet mass: enough for valid dynamics.
        link_len = float(np.hypot(DH_A[i], DH_D[i]))
        inertia = pin.Inertia.FromCylinder(LINK_MASSES[i], 0.04, max(link_len, 0.05))
        model.appendBodyToJoint(parent, inertia, pin.SE3(dh_fixed(i)))
        model.addFrame(pin.Frame(f"link_{i + 1}", parent, pin.SE3(dh_fixed(i)), pin.FrameType.BODY))
    tool0 = model.addFrame(
        pin.Frame("tool0", parent, pin.SE3(dh_fixed(5)), pin.FrameType.OP_FRAME)
    )
    model.addFrame(
        pin.Frame("tcp", parent, tool0, pin.SE3(dh_fixed(5) @ T_tool0_tcp), pin.FrameType.OP_FRAME)
    )

    geom = pin.GeometryModel()
    for c in LINK_CAPSULES:
        length = float(np.linalg.norm(np.subtract(c.p1, c.p0)))
        to_dh = np.eye(4) if c.frame == 0 else dh_fixed(c.frame - 1)
        geom.addGeometryObject(
            pin.GeometryObject(c.name, c.frame, pin.SE3(to_dh @ capsule_local_pose(c)),
                               coal.Capsule(c.radius, length))
        )
    for i, j in SELF_COLLISION_PAIRS:
        geom.addCollisionPair(pin.CollisionPair(i, j))
    return model, geom
