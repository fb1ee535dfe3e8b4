"""Calibrations run on connected devices, for ``armimic calibrate camera|robot`` (and any other
front end): the routines of ``sessions.calibrate`` fed by the headset, camera and robot.

With real devices a run waits for the person. It says (``Person.say``, one line each) which
point or pose is next and each touch's residual as it goes, and repeats what it waits for every
HEARTBEAT_S of wall time, so it is never silent for long. Touches of the board's rings by the
fingertip are confirmed on the left controller (``TouchRoutine``); the robot's tool tip on a
ring, or the arm at a hand-eye pose, by ``Person.confirm`` (Enter in the CLI).

On the mock world (``stand_in``: every device the routine uses is the mock's) the mock's
stand-in person (``hal.mock.calibration_person``) does what is asked, the world stepped
TICK_S at a time (simulated time: a routine takes a second or two of wall time).

Nothing here stores anything: the caller saves the result (``sessions.calibrations``), so a run
that fails or is interrupted (KeyboardInterrupt passes through) leaves no file. Failures raise
``core.rigid_fit.CalibrationError`` (``BoardNotFound`` is one) saying what was wrong.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

from core.board import (
    DEFAULT_BOARD,
    GRIPPER_PLATE,
    BoardDetection,
    BoardNotFound,
    BoardSpec,
    detect_plate,
)
from core.poses import FloatArray
from core.rigid_fit import CalibrationError
from hal.base import Device, HeadsetLink, RgbdCamera, RobotArm
from hal.config import HalConfig
from hal.factory import Devices
from hal.mock import calibration_person as person_mock
from hal.mock.camera import MockCamera
from hal.mock.headset import MockHeadset
from hal.mock.robot import MockRobot
from hal.mock.world import MockWorld
from hal.types import CameraIntrinsics, EgocentricImage, RgbdFrame
from sessions.anchor import pose_difference
from sessions.builder import session_devices
from sessions.calibrate import (
    MIN_HANDEYE_POSES,
    CalibrationResult,
    RobotTouchRoutine,
    TouchEvent,
    TouchRoutine,
    board_in_frames,
    board_in_image,
    board_track_cam,
    hand_eye,
    run_touch,
)

#: Wall time [s] after which a waiting run says again what it waits for.
HEARTBEAT_S = 4.0
#: Mock world time [s] advanced per loop step (a new headset sample each step at 72-90 Hz).
TICK_S = 0.02
#: Camera frames the board's pose in the camera is averaged over.
CAMERA_FRAMES = 5
#: Headset views of the board the board method takes (>= MIN_BOARD_IMAGES), each at least
#: VIEW_CHANGE_MM / VIEW_CHANGE_DEG from the others (the spread between views is the residual).
BOARD_VIEWS = 5
VIEW_CHANGE_MM, VIEW_CHANGE_DEG = 20.0, 3.0
#: Wall time [s] the board method waits for a first headset image before it gives up.
NO_IMAGES_S = 10.0
#: Robot poses a hand-eye run takes with the gripper plate seen (>= MIN_HANDEYE_POSES).
HANDEYE_POSES = 10
#: Mock world time [s] a stand-in routine may take before it is given up as stuck.
MOCK_LIMIT_S = 300.0


@dataclass(frozen=True)
class Person:
    """What a run needs of the person at the console. say: show one progress line; confirm:
    polled while a robot routine waits, True once per confirmation (it may block briefly)."""

    say: Callable[[str], None]
    confirm: Callable[[], bool]


@dataclass(frozen=True)
class RunResult:
    """A finished run: the calibration and the serials of the devices used (role -> serial)."""

    result: CalibrationResult
    devices: dict[str, str]


def calibration_devices(hal_config: HalConfig, *, images: bool, robot: bool,
                        seed: int | None = None) -> Devices:  # fmt: skip
    """The devices of ``hal_config`` for a calibration (not connected). A mock world steps in
    simulated time (world ``seed`` if given) and renders headset images only when ``images``;
    for a ``robot`` calibration it shows the arm in the camera's view (a calibrated arm is a
    real one) unless ``[hal.world] show_robot`` says otherwise."""
    world = dict(hal_config.world)
    if robot:
        world.setdefault("show_robot", True)
    return session_devices(dataclasses.replace(hal_config, world=world), seed=seed,
                           images=images)  # fmt: skip


def stand_in(devices: Devices, *used: Device | None) -> MockWorld | None:
    """The mock world whose stand-in person does the routine, when every device in ``used``
    is a mock backend of it; None with real devices (a person does it)."""
    mocks = (MockHeadset, MockCamera, MockRobot)
    if devices.world is None or not all(isinstance(d, mocks) for d in used):
        return None
    return devices.world


class _Pace:
    """The loop's clock: steps a stepped mock world by TICK_S; says ``waiting: <prompt>`` when
    nothing was said for HEARTBEAT_S of wall time; gives a mock routine MOCK_LIMIT_S."""

    def __init__(self, world: MockWorld | None, person: Person) -> None:
        self.world = world
        self._say = person.say
        self._said_s = time.monotonic()
        self._end_ns = 0 if world is None else world.t_ns + int(MOCK_LIMIT_S * 1e9)

    def say(self, text: str) -> None:
        self._say(text)
        self._said_s = time.monotonic()

    def tick(self, prompt: str) -> None:
        if self.world is not None and not self.world.realtime:
            self.world.step(TICK_S)
        if time.monotonic() - self._said_s >= HEARTBEAT_S:
            self.say(f"waiting: {prompt}")

    @property
    def mock_expired(self) -> bool:
        return self.world is not None and self.world.t_ns > self._end_ns


@dataclass(frozen=True)
class CameraBoard:
    """The board seen by the fixed camera: the frames read, its pose averaged over them and the
    camera's serial."""

    frames: tuple[RgbdFrame, ...]
    detection: BoardDetection
    serial: str


def board_in_camera(camera: RgbdCamera, pace: _Pace,
                    spec: BoardSpec = DEFAULT_BOARD) -> CameraBoard:  # fmt: skip
    """The board's pose in the camera over CAMERA_FRAMES frames; raises BoardNotFound (no
    board in view, partly hidden) saying why."""
    frames: list[RgbdFrame] = []
    for _ in range(CAMERA_FRAMES):
        frames.append(camera.read_latest(max_age_s=1.0))
        for _ in range(2):  # a 30 Hz mock camera renders a new frame every other step
            pace.tick("reading the camera")
    board = board_in_frames(frames, spec)
    pace.say(f"board found in the camera: {board.n_corners} corners, reprojection "
             f"{board.reprojection_rms_px:.2f} px")  # fmt: skip
    return CameraBoard(tuple(frames), board, frames[-1].serial)


def _touch_line(event: TouchEvent, check_mm: float | None) -> str:
    if not event.accepted or check_mm is None:
        return event.message
    return f"{event.message}, residual so far {check_mm:.1f} mm"


def camera_touch(devices: Devices, person: Person, spec: BoardSpec = DEFAULT_BOARD) -> RunResult:
    """T_track_cam by the touch method: the board in the camera, then the right index fingertip
    on each ring in turn, each confirmed with the left controller's trigger or X."""
    headset, camera = devices.headset, _camera(devices)
    world = stand_in(devices, headset, camera)
    pace = _Pace(world, person)
    seen = board_in_camera(camera, pace, spec)
    routine = TouchRoutine(seen.detection, spec)
    if world is not None:
        person_mock.touch_rings(world, routine.points)
    pace.say(f"{routine.progress()}: rest the right index fingertip on the ring's centre and "
             "press the left controller's trigger (or X)")  # fmt: skip

    def on_event(event: TouchEvent) -> None:
        pace.say(_touch_line(event, routine.last_touch_check_mm() if event.accepted else None))
        if event.accepted and not routine.done:
            pace.say(routine.progress())

    def should_stop() -> bool:
        return world is not None and (not world.operator.routine_active or pace.mock_expired)

    run_touch(headset, routine, lambda: pace.tick(routine.progress()), on_event, should_stop)
    return RunResult(routine.result(), {"camera": seen.serial})


def camera_board(devices: Devices, person: Person, spec: BoardSpec = DEFAULT_BOARD) -> RunResult:
    """T_track_cam by the board method: the board in the camera, then in BOARD_VIEWS headset
    images from different head poses as the person looks at it."""
    headset, camera = devices.headset, _camera(devices)
    world = stand_in(devices, headset, camera)
    pace = _Pace(world, person)
    seen = board_in_camera(camera, pace, spec)
    if world is not None:
        person_mock.look_at_board(world)
    prompt = (f"look at the board from 40-50 cm, moving your head a little between looks "
              f"({BOARD_VIEWS} views)")  # fmt: skip
    pace.say(prompt)
    views = _board_views(headset, pace, prompt, spec)
    return RunResult(board_track_cam(seen.frames, views, spec), {"camera": seen.serial})


def _board_views(headset: HeadsetLink, pace: _Pace, prompt: str,
                 spec: BoardSpec) -> list[EgocentricImage]:  # fmt: skip
    """Headset images with the board in view, each from a head pose VIEW_CHANGE_MM /
    VIEW_CHANGE_DEG away from the others', until BOARD_VIEWS (or the stand-in is done)."""
    views: list[EgocentricImage] = []
    last_seq, started = -1, time.monotonic()
    world = pace.world
    while len(views) < BOARD_VIEWS:
        pace.tick(f"{prompt}: {len(views)} taken")
        if world is not None and (not world.operator.routine_active or pace.mock_expired):
            break
        image = headset.read_image()
        if image is None or image.seq == last_seq:
            if last_seq < 0 and time.monotonic() - started > NO_IMAGES_S:
                raise CalibrationError("the headset sends no passthrough images: use "
                                       "--method touch")  # fmt: skip
            continue
        last_seq = image.seq
        if any(_same_view(image, v) for v in views):
            continue
        try:
            board_in_image(image, spec)
        except BoardNotFound:
            continue
        views.append(image)
        pace.say(f"view {len(views)} of {BOARD_VIEWS} taken")
    return views


def _same_view(a: EgocentricImage, b: EgocentricImage) -> bool:
    if a.T_head is None or b.T_head is None:
        return False
    mm, deg = pose_difference(a.T_head, b.T_head)
    return mm < VIEW_CHANGE_MM and deg < VIEW_CHANGE_DEG


def robot_touch(devices: Devices, person: Person, T_tool0_tip: FloatArray,
                spec: BoardSpec = DEFAULT_BOARD) -> RunResult:  # fmt: skip
    """T_base_cam by touching the rings with the tool tip (``T_tool0_tip``, 4x4 [m] in the
    flange frame), the arm jogged or in freedrive, each touch confirmed (``Person.confirm``)."""
    camera, robot = _camera(devices), _robot(devices)
    world = stand_in(devices, camera, robot)
    pace = _Pace(world, person)
    seen = board_in_camera(camera, pace, spec)
    routine = RobotTouchRoutine(seen.detection, spec, T_tool0_tip)
    confirm = person.confirm
    if world is not None:
        person_mock.guide_arm_to_rings(world, routine.points, robot.read_state().q)
        confirm = partial(person_mock.took_confirmation, world)
    pace.say(f"{routine.progress()}: put the tool tip on the ring's centre (freedrive or jog), "
             "then confirm")  # fmt: skip
    while not routine.done:
        pace.tick(routine.progress())
        if confirm():
            event = routine.confirm(robot.read_state().q)
            if event is not None:
                pace.say(_touch_line(event, routine.last_touch_check_mm()))
                if not routine.done:
                    pace.say(routine.progress())
        elif world is not None and (not world.freedrive.active or pace.mock_expired):
            break
    return RunResult(routine.result(), {"camera": seen.serial})


def robot_handeye(devices: Devices, person: Person) -> RunResult:
    """T_base_cam by hand-eye (eye-to-hand): the gripper plate (``core.board.GRIPPER_PLATE``)
    seen by the camera at HANDEYE_POSES arm poses, each confirmed by the person once the arm is
    still there (on the mock the arm is moved to poses the stand-in picks; a pose where the
    plate is not seen is skipped there and asked again with real devices)."""
    camera, robot = _camera(devices), _robot(devices)
    world = stand_in(devices, camera, robot)
    pace = _Pace(world, person)
    planned = None if world is None else person_mock.arm_poses_for_handeye(world, HANDEYE_POSES)
    T_base_tcp: list[FloatArray] = []
    plates: list[BoardDetection] = []
    serial = ""
    intrinsics: CameraIntrinsics | None = None
    for i in itertools.count():
        if len(plates) == HANDEYE_POSES or (planned is not None and i == len(planned)):
            break
        prompt = (f"pose {len(plates) + 1} of {HANDEYE_POSES}: move the arm (freedrive) "
                  "so the gripper plate faces the camera, tilted another way than before, "
                  "hold it still and confirm")  # fmt: skip
        if planned is not None:
            robot.move_j(planned[i])
            for _ in range(2):
                pace.tick(prompt)
        else:
            pace.say(prompt)
            while not person.confirm():
                pace.tick(prompt)
        state, frame = robot.read_state(), camera.read_latest(max_age_s=1.0)
        serial = frame.serial
        try:
            plate = detect_plate(frame.color, frame.intrinsics, GRIPPER_PLATE)
        except BoardNotFound as exc:
            pace.say(f"pose {i + 1}: {exc}; not used")
            continue
        T_base_tcp.append(state.T_base_tcp)
        plates.append(plate)
        intrinsics = frame.intrinsics
        pace.say(f"pose {len(plates)} of {HANDEYE_POSES}: plate seen, {plate.n_corners} "
                 f"corners, reprojection {plate.reprojection_rms_px:.2f} px")  # fmt: skip
    if intrinsics is None or len(plates) < MIN_HANDEYE_POSES:
        raise CalibrationError(f"the gripper plate was seen at {len(plates)} poses, need "
                               f">= {MIN_HANDEYE_POSES}: nothing stored")  # fmt: skip
    return RunResult(hand_eye(T_base_tcp, plates, intrinsics), {"camera": serial})


def _camera(devices: Devices) -> RgbdCamera:
    if devices.camera is None:
        raise CalibrationError("this calibration needs the external camera: add [hal.camera]")
    return devices.camera


def _robot(devices: Devices) -> RobotArm:
    if devices.robot is None:
        raise CalibrationError("this calibration needs the robot: add [hal.robot]")
    return devices.robot
