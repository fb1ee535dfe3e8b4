"""What the Calibration screen shows and runs, over the live session's devices (no textual here).

The stored calibrations of one camera at a glance (``stored_rows``); the camera pose the live
session uses now, with its residual, age and drift (``live_source``); and the two camera
calibrations, run on the devices of the paused live session (``SessionLive.pause``, so the
routine reads the headset alone):

- ``TouchRun``: the board found in the external camera, then ``sessions.calibrate.TouchRoutine``
  fed with every headset sample; the person confirms each ring with the left controller's trigger
  or X. On the mock world ``ask_mock_operator`` has the mock operator touch the rings that are
  left (``hal.mock.calibration_person.touch_rings``).
- ``BoardRun``: the board in the camera and in headset images from several head poses
  (``sessions.calibrate.board_track_cam``); on the mock world the mock operator looks at it.

Nothing is stored until ``save``; then a fresh live session starts on the same devices
(``SessionLive.resume``) and takes the new calibration. ``cancel`` resumes without storing.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from core.board import DEFAULT_BOARD, BoardDetection, BoardNotFound, BoardSpec, TouchPoint
from core.rigid_fit import CalibrationError
from hal.base import HeadsetLink
from hal.factory import Devices
from hal.mock import calibration_person
from hal.mock.config import MockHeadsetConfig
from hal.mock.world import MockWorld
from hal.types import EgocentricImage, RgbdFrame
from sessions import calibrations
from sessions.anchor import DEFAULT_CAMERA, age_text, pose_difference
from sessions.calibrate import (
    CalibrationResult,
    TouchEvent,
    TouchRoutine,
    board_in_frames,
    board_in_image,
    board_track_cam,
)
from sessions.live import SessionStatus

if TYPE_CHECKING:
    from console.live_backend import SessionLive

#: What each kind of calibration is for, as the screen names it.
KIND_TEXT = {"track_cam": "camera ↔ headset", "base_cam": "camera ↔ robot",
             "cam_base": "robot base placement"}  # fmt: skip
#: World time [s] a stepped mock world advances per loop step (a new headset sample each step).
TICK_S = 0.02
#: Camera frames the board's pose in the camera is averaged over.
CAMERA_FRAMES = 5
#: Headset views of the board the board method takes, each this far from the others [mm, deg]
#: (the spread between views is its residual).
BOARD_VIEWS = 5
VIEW_CHANGE_MM, VIEW_CHANGE_DEG = 20.0, 3.0
#: Headset time [s] the board method looks for views before it gives up.
BOARD_WAIT_S = 30.0


@dataclass(frozen=True)
class StoredRow:
    """The current stored calibration of one kind: method, RMS residual [mm] (None: none
    measured), age [s] and what ``sessions.calibrations.check`` finds wrong; method None when
    there is none."""

    kind: str
    method: str | None = None
    residual_mm: float | None = None
    age_s: float | None = None
    problems: tuple[str, ...] = ()

    def text(self) -> str:
        """One line: ``camera ↔ headset  touch  4.1 mm  2 h ago``."""
        what = f"{self.kind:9} {KIND_TEXT[self.kind]:20}"
        if self.method is None:
            return f"{what} none"
        residual = "-" if self.residual_mm is None else f"{self.residual_mm:.1f} mm"
        age = "" if self.age_s is None else f"{age_text(self.age_s)} ago"
        return f"{what} {self.method:8} {residual:>8}  {age}"


def stored_rows(root: Path, camera: str, now_unix_s: float) -> tuple[StoredRow, ...]:
    """The current calibration of each kind for ``camera`` (``calibrations.KINDS`` order)."""
    rows = []
    for kind in calibrations.KINDS:
        cal = calibrations.current(root, kind, camera)
        if cal is None:
            rows.append(StoredRow(kind))
            continue
        rows.append(StoredRow(kind, cal.method, cal.residual_mm, now_unix_s - cal.created,
                              tuple(calibrations.check(cal, now_unix_s))))  # fmt: skip
    return tuple(rows)


@dataclass(frozen=True)
class LiveSource:
    """Where the live session's camera pose comes from now: ``SessionStatus.calibration_text``
    ("calibration: touch 4.1 mm, 2 h ago"), the source (``config`` | ``revealed`` | ``stored`` |
    ``board``; None: no camera pose), and the last board re-anchor's drift [mm, deg] (None:
    none above ``sessions.anchor.DRIFT_MM`` / ``DRIFT_DEG``)."""

    text: str
    source: str | None
    drift: tuple[float, float] | None


def live_source(status: SessionStatus) -> LiveSource:
    anchor = status.calibration
    return LiveSource(status.calibration_text, None if anchor is None else anchor.source,
                      status.drift)  # fmt: skip


@dataclass(frozen=True)
class TouchRecord:
    """One accepted touch: the ring and how well it agrees with the earlier ones [mm] (the
    rigid fit's residual at it from the 4th touch on; None for the first)."""

    point: TouchPoint
    check_mm: float | None


@dataclass(frozen=True)
class RoutineView:
    """A calibration routine as the screen shows it.

    method: ``touch`` | ``board``; stage: ``camera`` (finding the board in the camera), ``touch``
    (waiting for the next ring), ``looking`` (board method: collecting headset views),
    ``fitted`` (a result to save, redo or cancel), ``failed`` (error says why; nothing stored);
    points: the rings in order; touches: those accepted so far; message: the last thing that
    happened (a refusal when refused); views: headset views taken (board method); result: the
    fit once ``fitted``; mock: the mock operator is doing it."""

    method: str
    stage: str
    points: tuple[TouchPoint, ...] = ()
    touches: tuple[TouchRecord, ...] = ()
    message: str = ""
    refused: bool = False
    views: int = 0
    result: CalibrationResult | None = None
    error: str | None = None
    mock: bool = False

    @property
    def next_point(self) -> TouchPoint | None:
        n = len(self.touches)
        return self.points[n] if self.stage == "touch" and n < len(self.points) else None


class _Run:
    """What both routines share: the devices, the stepped mock world's clock, the view."""

    def __init__(self, devices: Devices, stepped: bool, method: str,
                 spec: BoardSpec = DEFAULT_BOARD) -> None:  # fmt: skip
        if devices.camera is None:
            raise CalibrationError("the camera calibration needs the external camera: add "
                                   "[hal.camera] to the HAL config")  # fmt: skip
        self.devices = devices
        self.camera = devices.camera
        self.headset: HeadsetLink = devices.headset
        self.spec = spec
        self.stepped = stepped
        self.lock = threading.Lock()
        self.view = RoutineView(method, "camera")
        self.frames: tuple[RgbdFrame, ...] = ()

    def tick(self) -> None:
        """Advance a stepped mock world by TICK_S (a real-time one moves by itself)."""
        if self.stepped and self.devices.world is not None:
            self.devices.world.step(TICK_S)

    def board_in_camera(self) -> BoardDetection:
        """The board's pose in the camera over CAMERA_FRAMES frames; BoardNotFound says why
        not (no board in view, partly hidden)."""
        frames = []
        for _ in range(CAMERA_FRAMES):
            frames.append(self.camera.read_latest(max_age_s=1.0))
            for _ in range(2):  # a 30 Hz mock camera renders a new frame every other step
                self.tick()
        self.frames = tuple(frames)
        return board_in_frames(frames, self.spec)

    @property
    def serials(self) -> dict[str, str]:
        """The devices' serials by role, stored with the calibration."""
        return {"camera": self.frames[-1].serial} if self.frames else {}

    def _fitted(self, result: CalibrationResult) -> RoutineView:
        """The fit to save, or why it would be refused (residual above the kind's limit)."""
        why = calibrations.refusal(result.to_file())
        text = (f"fit of {result.points}: residual {result.residual_mm:.1f} mm (limit "
                f"{calibrations.MAX_RESIDUAL_MM[result.kind]:.0f} mm)")  # fmt: skip
        return _replace(self.view, stage="fitted", result=result, message=why or text,
                        refused=why is not None)

    def fail(self, why: str) -> RoutineView:
        with self.lock:
            self.view = _replace(self.view, stage="failed", error=why, message=why, refused=True)
            return self.view


def _replace(view: RoutineView, **changes: object) -> RoutineView:
    return replace(view, **changes)  # type: ignore[arg-type]


class TouchRun(_Run):
    """The camera touch routine on ``devices`` (module docstring). stepped: the devices' mock
    world moves only when the routine steps it. mock_world: the world whose mock operator
    ``ask_mock_operator`` asks (None with a real headset)."""

    def __init__(self, devices: Devices, stepped: bool, mock_world: MockWorld | None,
                 spec: BoardSpec = DEFAULT_BOARD) -> None:  # fmt: skip
        super().__init__(devices, stepped, "touch", spec)
        self.mock_world = mock_world
        self.routine: TouchRoutine | None = None

    def begin(self) -> RoutineView:
        """Find the board in the camera and wait for the first ring (BoardNotFound: not seen)."""
        detection = self.board_in_camera()
        with self.lock:
            self.routine = TouchRoutine(detection, self.spec)
            self.view = _replace(self.view, stage="touch", points=self.routine.points,
                                 message=f"board found in the camera: {detection.n_corners} "
                                 f"corners, {detection.reprojection_rms_px:.2f} px")  # fmt: skip
            return self.view

    def ask_mock_operator(self) -> RoutineView:
        """The mock operator touches the rings still to do, in order, confirming each."""
        world, routine = self.mock_world, self.routine
        if world is None or routine is None:
            raise CalibrationError("there is no mock operator here: touch the rings yourself")
        with self.lock, world.lock:
            calibration_person.touch_rings(world, routine.points[routine.touched:])
            self.view = _replace(self.view, mock=True, refused=False,
                                 message="the mock operator is touching the rings")
            return self.view

    def step(self) -> RoutineView | None:
        """One headset sample fed to the routine; the new view when it changed, else None."""
        routine = self.routine
        assert routine is not None  # begin() first
        self.tick()
        sample = self.headset.read_next(timeout_s=0.0 if self.stepped else 0.1)
        if sample is None:
            return None
        with self.lock:
            event = routine.feed(sample)
            if event is None:
                return None
            return self._after(event)

    def _after(self, event: TouchEvent) -> RoutineView:
        assert self.routine is not None
        touches = self.view.touches
        if event.accepted:
            touches = (*touches, TouchRecord(event.point, self.routine.last_touch_check_mm()))
        self.view = _replace(self.view, touches=touches, message=event.message,
                             refused=not event.accepted)  # fmt: skip
        if self.routine.done:
            self.view = self._fit()
        return self.view

    def _fit(self) -> RoutineView:
        assert self.routine is not None
        try:
            return self._fitted(self.routine.result())
        except CalibrationError as exc:  # collinear touches: nothing to store
            return _replace(self.view, stage="failed", error=f"{exc}: nothing stored",
                            message=f"{exc}: nothing stored", refused=True)  # fmt: skip

    def finish_early(self) -> RoutineView:
        """Fit the touches so far (>= 4) without the remaining rings."""
        with self.lock:
            if self.routine is None or not self.routine.can_finish:
                n = 0 if self.routine is None else self.routine.touched
                self.view = _replace(self.view, refused=True,
                                     message=f"{n} ring(s) touched: at least 4 are needed")
                return self.view
            self.view = self._fit()
            return self.view

    def undo(self) -> RoutineView:
        """Forget the last accepted touch: that ring is next again (the mock operator, when it
        was asked, goes back to it)."""
        with self.lock:
            routine = self.routine
            if routine is None or routine.touched == 0 or self.view.stage != "touch":
                return self.view
            routine.redo_last()
            self.view = _replace(self.view, touches=self.view.touches[:-1], refused=False,
                                 message=f"touch {routine.touched + 1} again")  # fmt: skip
        if self.view.mock:
            return self.ask_mock_operator()
        return self.view


class BoardRun(_Run):
    """The camera board method on ``devices``: the board in the camera, then BOARD_VIEWS headset
    images of it from different head poses (``board_track_cam``)."""

    def __init__(self, devices: Devices, stepped: bool, mock_world: MockWorld | None,
                 spec: BoardSpec = DEFAULT_BOARD) -> None:  # fmt: skip
        super().__init__(devices, stepped, "board", spec)
        self.mock_world = mock_world
        self.images: list[EgocentricImage] = []

    def run(self, on_view: Callable[[RoutineView], object],
            should_stop: Callable[[], bool]) -> RoutineView:
        """The whole method; each change goes to ``on_view``; returns the last view."""
        try:
            self.board_in_camera()
        except BoardNotFound as exc:
            return self.fail(f"{exc}: nothing stored")
        self.view = _replace(self.view, stage="looking", mock=self.mock_world is not None,
                             message=f"look at the board from 40-50 cm, moving your head a "
                             f"little between looks ({BOARD_VIEWS} views)")  # fmt: skip
        on_view(self.view)
        if self.mock_world is not None:
            with self.mock_world.lock:
                calibration_person.look_at_board(self.mock_world)
        end_ns = self.headset.clock_ns() + int(BOARD_WAIT_S * 1e9)
        last_t = -1
        while len(self.images) < BOARD_VIEWS and not should_stop():
            if self.headset.clock_ns() > end_ns:
                break
            self.tick()
            image = self.headset.read_image()
            if image is None or image.t_ns == last_t:
                continue
            last_t = image.t_ns
            if image.T_head is None or any(_same_view(image, v) for v in self.images):
                continue
            try:
                board_in_image(image, self.spec)
            except BoardNotFound:
                continue
            self.images.append(image)
            self.view = _replace(self.view, views=len(self.images),
                                 message=f"view {len(self.images)} of {BOARD_VIEWS} taken")
            on_view(self.view)
        try:
            result = board_track_cam(self.frames, self.images, self.spec)
        except CalibrationError as exc:  # BoardNotFound is one
            return self.fail(f"{exc}: nothing stored")
        self.view = self._fitted(result)
        return self.view


def _same_view(a: EgocentricImage, b: EgocentricImage) -> bool:
    assert a.T_head is not None and b.T_head is not None
    mm, deg = pose_difference(a.T_head, b.T_head)
    return mm < VIEW_CHANGE_MM and deg < VIEW_CHANGE_DEG


class Calibrator:
    """The Calibration screen's hold on a ``SessionLive``: its stored calibrations and camera
    source, and the routines run on its devices while it is paused."""

    def __init__(self, live: SessionLive, camera: str = DEFAULT_CAMERA) -> None:
        self.live = live
        self.root = live.data_dir
        self.camera = camera
        headset = live.hal_config.headset
        self._mock_operator = isinstance(headset, MockHeadsetConfig)

    @property
    def has_mock_operator(self) -> bool:
        """Whether a mock operator plays the headset (it can do the routines when asked)."""
        return self._mock_operator

    def source(self) -> LiveSource | None:
        """The live session's camera source now (None before it started)."""
        session = self.live.session
        return None if session is None else live_source(session.status())

    def _devices(self) -> tuple[Devices, MockWorld | None]:
        devices = self.live.pause()
        return devices, devices.world if self._mock_operator else None

    def touch(self) -> TouchRun:
        """Pause the live session and make a touch routine on its devices."""
        devices, world = self._devices()
        try:
            return TouchRun(devices, self.live.stepped, world)
        except CalibrationError:
            self.live.resume()
            raise

    def board(self) -> BoardRun:
        """Pause the live session and make a board run on its devices."""
        devices, world = self._devices()
        try:
            return BoardRun(devices, self.live.stepped, world)
        except CalibrationError:
            self.live.resume()
            raise

    def save(self, run: TouchRun | BoardRun) -> Path:
        """Store the run's fit (CalibrationError: none, or refused; the session stays paused
        for a redo), then resume the live session on it."""
        result = run.view.result
        if result is None:
            raise CalibrationError("no fit to save: finish the routine first")
        path = calibrations.save_calibration(self.root, result.to_file(self.camera, run.serials))
        self.live.resume()
        return path

    def cancel(self) -> None:
        """Resume the live session without storing anything."""
        self.live.resume()
