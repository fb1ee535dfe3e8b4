"""Calibration routines: pure logic driven by device readings (no UI, no device I/O of its own).

Frames: ``track`` (headset tracking), ``cam`` (external camera optical frame), ``base`` (robot
base), ``board`` (core.board). Every routine returns a :class:`CalibrationResult`, which
``sessions.calibrations.save_calibration`` stores (``result.to_file(...)``).

API for front ends (the CLI ``armimic calibrate`` and the console's Calibration screen):

- Board method, one call: ``board_track_cam(camera_frames, ego_images, spec)``: the board seen
  by the RGB-D camera (PnP with the frame's intrinsics) and by the headset's passthrough camera
  (``EgocentricImage.T_head @ T_head_cam`` at exposure) gives T_track_cam per headset image; the
  result is their mean, its residual their spread over the board's corners.
- Touch method, a state machine: ``r = TouchRoutine(board_in_cam, spec)`` with the board's pose
  in the camera from ``core.board.detect_board``. Show ``r.progress()`` (one line, e.g. "touch
  point 3 of 5: ring 3, bottom right") and ``r.next_point``; feed every ``HeadsetSample`` to
  ``r.feed(sample)``, which returns a :class:`TouchEvent` (accepted, or refused with a reason the
  UI shows) when the operator confirms with the left controller's trigger or X button, else None.
  Once ``r.can_finish`` (>= 4 points), ``r.result()`` fits; ``r.done`` when every point is in.
  ``r.redo_last()`` drops the last accepted touch.
- Robot touch, the same state machine: ``RobotTouchRoutine(board_in_cam, spec, T_tool0_tip)``;
  ``confirm(q)`` when the TCP (or pointer tip) rests on the next point (jogged or in freedrive).
- Hand-eye (eye-to-hand, the camera fixed, a small ChArUco plate on the gripper):
  ``hand_eye(T_base_tcp, plates, intrinsics)`` over >= 8 robot poses, the plate's corners of
  all images refined jointly.
- ``run_touch(headset, routine, tick, on_event, should_stop)`` drives a TouchRoutine from a
  headset until every point is in (or ``should_stop``); ``tick`` advances a stepped mock world.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares

from core.board import (
    DEFAULT_BOARD,
    FINGERTIP_RADIUS_M,
    BoardDetection,
    BoardNotFound,
    BoardSpec,
    PinholeModel,
    TouchPoint,
    detect_board,
    touch_points,
)
from core.kinematics import fk
from core.poses import FloatArray, invert, rotation_angle
from core.rigid_fit import MIN_POINTS, CalibrationError, fit_rigid
from hal.base import HeadsetLink
from hal.types import INDEX_TIP, EgocentricImage, HeadsetSample, RgbdFrame
from sessions.calibrations import CalibrationFile

#: Tracked fingertip samples averaged for one touch (the last ones before the confirm).
FINGERTIP_WINDOW = 5
#: Headset images of the board the board method needs (one gives no spread to report).
MIN_BOARD_IMAGES = 3
#: Robot poses hand-eye needs, and how far apart in rotation [deg] at least two must be.
MIN_HANDEYE_POSES = 8
MIN_HANDEYE_ROTATION_DEG = 15.0
#: A controller trigger counts as pressed above this [0, 1].
TRIGGER_PRESSED = 0.5


@dataclass(frozen=True)
class CalibrationResult:
    """A computed calibration. kind: ``track_cam`` (T = T_track_cam) or ``base_cam``
    (T = T_base_cam); method: ``board`` | ``touch`` | ``handeye``; T: 4x4 [m]; residuals_mm: per
    point (touch), per corner and image (board) or per pose (hand-eye) [mm]; residual_mm: their
    RMS [mm]; points: touches, headset images or robot poses used."""

    kind: str
    method: str
    T: FloatArray
    residuals_mm: tuple[float, ...]
    residual_mm: float
    points: int

    def to_file(self, camera: str = "camera", devices: Mapping[str, str] | None = None,
                board: BoardSpec | None = DEFAULT_BOARD) -> CalibrationFile:  # fmt: skip
        return CalibrationFile(kind=self.kind, T=self.T, method=self.method, camera=camera,
                               residual_mm=self.residual_mm, residuals_mm=self.residuals_mm,
                               points=self.points, devices=dict(devices or {}),
                               board=board)  # fmt: skip


def _result(kind: str, method: str, T: FloatArray, residuals_m: FloatArray,
            points: int) -> CalibrationResult:  # fmt: skip
    mm = np.asarray(residuals_m, dtype=np.float64) * 1000.0
    return CalibrationResult(kind, method, T, tuple(float(r) for r in mm.round(3)),
                             float(np.sqrt(np.mean(mm**2))), points)  # fmt: skip


def mean_pose(Ts: Sequence[FloatArray]) -> FloatArray:
    """Mean of rigid transforms: mean translation, rotation = the mean rotation matrix projected
    back onto SO(3) (chordal L2 mean; exact for a spread of a few degrees)."""
    stack = np.asarray(Ts, dtype=np.float64)
    U, _, Vt = np.linalg.svd(stack[:, :3, :3].mean(axis=0))
    out = np.eye(4)
    out[:3, :3] = U @ np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt)))]) @ Vt
    out[:3, 3] = stack[:, :3, 3].mean(axis=0)
    return out


def _corners(spec: BoardSpec) -> FloatArray:
    """The board's inner corners, (n, 3) in the board frame [m]."""
    ij = itertools.product(range(1, spec.squares_x), range(1, spec.squares_y))
    return np.array([(i * spec.square_m, j * spec.square_m, 0.0) for i, j in ij])


def board_in_frames(frames: Sequence[RgbdFrame], spec: BoardSpec = DEFAULT_BOARD) -> BoardDetection:
    """The board's pose in the (fixed) camera, averaged over the frames it is found in; raises
    BoardNotFound with the last frame's reason when it is found in none."""
    found, why = [], "no camera frames"
    for frame in frames:
        try:
            found.append(detect_board(frame.color, frame.intrinsics, spec))
        except BoardNotFound as exc:
            why = str(exc)
    if not found:
        raise BoardNotFound(f"camera: {why}")
    best = min(found, key=lambda d: d.reprojection_rms_px)
    T = mean_pose([d.T_cam_board for d in found])
    rms = float(np.mean([d.reprojection_rms_px for d in found]))
    return BoardDetection(T, best.n_corners, rms, best.image_points, best.object_points)


def board_in_image(image: EgocentricImage, spec: BoardSpec = DEFAULT_BOARD) -> FloatArray:
    """T_track_board [m] from one headset image (``T_head @ T_head_cam`` at exposure and the
    board found in it); raises BoardNotFound saying why not."""
    if image.T_head is None or image.intrinsics is None or image.T_head_cam is None:
        raise BoardNotFound("headset images carry no head pose, intrinsics or camera pose: use "
                            "--method touch")  # fmt: skip
    gray = cv2.imdecode(np.frombuffer(image.jpeg, np.uint8), cv2.IMREAD_GRAYSCALE)
    if gray is None:
        raise BoardNotFound(f"headset image {image.seq} is not a JPEG")
    try:
        det = detect_board(np.asarray(gray, np.uint8), image.intrinsics, spec)
    except BoardNotFound as exc:
        raise BoardNotFound(f"headset image: {exc}") from exc
    return np.asarray(image.T_head @ image.T_head_cam @ det.T_cam_board)


def board_track_cam(camera_frames: Sequence[RgbdFrame], ego_images: Sequence[EgocentricImage],
                    spec: BoardSpec = DEFAULT_BOARD) -> CalibrationResult:  # fmt: skip
    """T_track_cam from the board seen by the camera and in >= MIN_BOARD_IMAGES headset images.

    Each headset image gives T_track_board = T_head @ T_head_cam @ T_hcam_board, hence
    T_track_cam = T_track_board @ inv(T_cam_board); the result is their mean. Residuals: per
    image and board corner, the distance [mm] between the corner placed by that image's estimate
    and by the mean: the spread between views, which a fixed bias common to all would not show.
    Raises BoardNotFound / CalibrationError saying what was missing.
    """
    T_cam_board = board_in_frames(camera_frames, spec).T_cam_board
    estimates, why = [], "no headset images"
    for image in ego_images:
        try:
            T_track_board = board_in_image(image, spec)
        except BoardNotFound as exc:
            why = str(exc)
            continue
        estimates.append(T_track_board @ invert(T_cam_board))
    if len(estimates) < MIN_BOARD_IMAGES:
        raise BoardNotFound(f"the board is in {len(estimates)} headset image(s), need "
                            f">= {MIN_BOARD_IMAGES}; last: {why}")  # fmt: skip
    T = mean_pose(estimates)
    corners_cam = _corners(spec) @ T_cam_board[:3, :3].T + T_cam_board[:3, 3]
    ref = corners_cam @ T[:3, :3].T + T[:3, 3]
    res = np.concatenate([np.linalg.norm(corners_cam @ E[:3, :3].T + E[:3, 3] - ref, axis=1)
                          for E in estimates])  # fmt: skip
    return _result("track_cam", "board", T, res, len(estimates))


@dataclass(frozen=True)
class TouchEvent:
    """A confirm during a touch routine. point: the point it was for; accepted: whether it was
    taken; p_measured: the fingertip (track) or tip (base) position used (3,) [m], None when
    refused; message: one line for the UI ("ring 3 taken (4 of 5)", or why it was refused)."""

    point: TouchPoint
    accepted: bool
    p_measured: FloatArray | None
    message: str


class _PointRoutine:
    """The points to touch, in order, and the fit once enough are in. Subclasses say how a
    measurement arrives; targets_cam are where the measured point must be, in the camera."""

    kind = ""

    def __init__(self, targets_cam: FloatArray, points: tuple[TouchPoint, ...]) -> None:
        self._targets_cam = targets_cam
        self.points = points
        self._measured: list[FloatArray] = []

    @property
    def next_point(self) -> TouchPoint | None:
        """The point to touch now, None when all are in."""
        return self.points[len(self._measured)] if not self.done else None

    @property
    def touched(self) -> int:
        return len(self._measured)

    @property
    def done(self) -> bool:
        return len(self._measured) == len(self.points)

    @property
    def can_finish(self) -> bool:
        return len(self._measured) >= MIN_POINTS

    def progress(self) -> str:
        """One line for a UI: what to do now."""
        p = self.next_point
        if p is None:
            return f"all {len(self.points)} points touched"
        return f"touch point {self.touched + 1} of {len(self.points)}: {p.label}"

    def last_touch_check_mm(self) -> float | None:
        """How well the last accepted touch agrees with the earlier ones [mm], for a UI as the
        routine goes: from MIN_POINTS touches on, the rigid fit's residual at it; before that
        (or while the touches are collinear) the largest difference between its distances to
        the earlier touches and the same distances on the board (a rigid motion keeps them).
        None before the second touch."""
        n = len(self._measured)
        if n < 2:
            return None
        measured, targets = np.array(self._measured), self._targets_cam[:n]
        if n >= MIN_POINTS:
            try:
                return float(fit_rigid(targets, measured).residuals_m[-1]) * 1000.0
            except CalibrationError:
                pass
        d_measured = np.linalg.norm(measured[:-1] - measured[-1], axis=1)
        d_board = np.linalg.norm(targets[:-1] - targets[-1], axis=1)
        return float(np.abs(d_measured - d_board).max()) * 1000.0

    def redo_last(self) -> None:
        """Forget the last accepted touch, so that point is next again."""
        if self._measured:
            self._measured.pop()

    def _take(self, p: FloatArray) -> TouchEvent:
        point = self.points[len(self._measured)]
        self._measured.append(p)
        return TouchEvent(point, True, p, f"{point.label} taken ({self.touched} of "
                          f"{len(self.points)})")  # fmt: skip

    def result(self) -> CalibrationResult:
        """The rigid fit of the touched points (>= MIN_POINTS); CalibrationError otherwise or
        when they are collinear."""
        n = len(self._measured)
        if n < MIN_POINTS:
            raise CalibrationError(f"{n} point(s) touched, need at least {MIN_POINTS}: nothing "
                                   "stored")  # fmt: skip
        fit = fit_rigid(self._targets_cam[:n], np.array(self._measured))
        return _result(self.kind, "touch", fit.T_dst_src, fit.residuals_m, n)


class TouchRoutine(_PointRoutine):
    """Camera ↔ headset by touching the board's rings with the tracked right index fingertip.

    board_in_cam: the board's pose in the camera (``detect_board``). The fingertip joint is the
    tip's centre, FINGERTIP_RADIUS_M above the ring along the board normal. A touch is confirmed
    by a rising edge of the left controller's trigger (> TRIGGER_PRESSED) or X button (the right
    hand is busy touching); the fingertip is the mean of the last FINGERTIP_WINDOW tracked
    samples. A confirm while the hand is not tracked is refused, with a reason."""

    kind = "track_cam"

    def __init__(self, board_in_cam: BoardDetection, spec: BoardSpec = DEFAULT_BOARD) -> None:
        points = touch_points(spec)
        above = np.array([0.0, 0.0, -FINGERTIP_RADIUS_M])  # board z points into the table
        tips_board = np.array([p.p_board for p in points]) + above
        T = board_in_cam.T_cam_board
        super().__init__(tips_board @ T[:3, :3].T + T[:3, 3], points)
        self._tips: deque[FloatArray] = deque(maxlen=FINGERTIP_WINDOW)
        self._pressed = True  # a button held when the routine starts is no confirm

    def feed(self, sample: HeadsetSample) -> TouchEvent | None:
        """Take one headset sample; a TouchEvent when it confirms a touch, else None."""
        tip = None if sample.hand_joints is None else sample.hand_joints[INDEX_TIP]
        if sample.hand_tracked and tip is not None and np.all(np.isfinite(tip)):
            self._tips.append(np.asarray(tip, dtype=np.float64))
        else:
            self._tips.clear()
        c = sample.controller
        pressed = c.trigger > TRIGGER_PRESSED or c.x
        rising = pressed and not self._pressed
        self._pressed = pressed
        point = self.next_point
        if not rising or point is None:
            return None
        if len(self._tips) < FINGERTIP_WINDOW:
            return TouchEvent(point, False, None, f"right hand not tracked: keep the index "
                              f"fingertip on {point.label} in the headset's view and press "
                              "again")  # fmt: skip
        return self._take(np.mean(np.array(self._tips), axis=0))


class RobotTouchRoutine(_PointRoutine):
    """Camera ↔ robot by touching the board's rings with the TCP or a pointer tip.

    T_tool0_tip: the tip in the flange frame (4x4 [m]; the TCP, or a pointer of known length).
    The tip rests on the printed surface: the target is the ring's centre itself."""

    kind = "base_cam"

    def __init__(self, board_in_cam: BoardDetection, spec: BoardSpec = DEFAULT_BOARD,
                 T_tool0_tip: FloatArray | None = None) -> None:  # fmt: skip
        points = touch_points(spec)
        T = board_in_cam.T_cam_board
        super().__init__(np.array([p.p_board for p in points]) @ T[:3, :3].T + T[:3, 3], points)
        self._T_tool0_tip = T_tool0_tip

    def confirm(self, q: FloatArray) -> TouchEvent | None:
        """The tip rests on the next point with the arm at joint angles q [rad]; None when all
        points are in already."""
        if self.done:
            return None
        return self._take(fk(q, self._T_tool0_tip)[:3, 3])


def hand_eye(T_base_tcp: Sequence[FloatArray], plates: Sequence[BoardDetection],
             intrinsics: PinholeModel) -> CalibrationResult:  # fmt: skip
    """T_base_cam, eye-to-hand: the camera fixed, the gripper plate seen at each robot pose.

    T_base_tcp[i]: the TCP in the base at pose i (4x4 [m]); plates[i]: the plate found in the
    camera image at that pose (``core.board.detect_plate``: its pose and its corners, image and
    plate frame), >= MIN_HANDEYE_POSES of them; intrinsics: the camera's (K, distortion).

    Two steps. OpenCV's solver (Park) gives a first T_base_cam from the per-image plate poses:
    written for eye-in-hand (it returns the camera in the gripper), it is handed the INVERTED
    gripper poses (the base in the TCP frame, as if the base were the moving "gripper"), and its
    answer is the camera in the base. A small plate's per-image pose is good to a few mm and a
    degree or more, so T_base_cam and the plate's mount on the TCP are then refined together
    (``refine_hand_eye``), minimising the reprojection error of every corner in every image.

    Residuals: per pose, the RMS distance [mm] at the plate between the corners seen and where
    the result puts them (their reprojection error [px] times depth / focal length).
    """
    A, B = list(T_base_tcp), list(plates)
    if len(A) != len(B) or len(A) < MIN_HANDEYE_POSES:
        raise CalibrationError(f"hand-eye needs >= {MIN_HANDEYE_POSES} robot poses with the plate "
                               f"seen, got {len(A)} poses and {len(B)} plates")  # fmt: skip
    spread = max(math.degrees(rotation_angle(a[:3, :3], b[:3, :3]))
                 for a, b in itertools.combinations(A, 2))  # fmt: skip
    if spread < MIN_HANDEYE_ROTATION_DEG:
        raise CalibrationError(f"the robot poses differ by at most {spread:.1f} deg in rotation, "
                               f"need >= {MIN_HANDEYE_ROTATION_DEG:.0f}: tilt the gripper "
                               "about different axes")  # fmt: skip
    inv = [invert(a) for a in A]
    seen = [b.T_cam_board for b in B]
    R, t = cv2.calibrateHandEye([T[:3, :3] for T in inv], [T[:3, 3] for T in inv],
                                [T[:3, :3] for T in seen], [T[:3, 3] for T in seen],
                                method=cv2.CALIB_HAND_EYE_PARK)  # fmt: skip
    T_base_cam = np.eye(4)
    T_base_cam[:3, :3] = R
    T_base_cam[:3, 3] = np.ravel(t)
    T_tcp_plate = mean_pose([a @ T_base_cam @ b for a, b in zip(inv, seen, strict=True)])
    T_base_cam, T_tcp_plate = refine_hand_eye(A, B, intrinsics, T_base_cam, T_tcp_plate)
    return _result("base_cam", "handeye", T_base_cam,
                   _handeye_residuals_m(A, B, intrinsics, T_base_cam, T_tcp_plate),
                   len(A))  # fmt: skip


def refine_hand_eye(T_base_tcp: Sequence[FloatArray], plates: Sequence[BoardDetection],
                    intrinsics: PinholeModel, T_base_cam: FloatArray,
                    T_tcp_plate: FloatArray) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """(T_base_cam, T_tcp_plate) [m] that minimise the reprojection error [px] of every plate
    corner in every image (Levenberg-Marquardt from the given first guesses): corner j of image
    i is predicted at ``K proj(inv(T_base_cam) @ T_base_tcp[i] @ T_tcp_plate @ p_j)``, with the
    camera's distortion. Raises CalibrationError when the solver does not converge."""
    K, dist = intrinsics.K, np.asarray(intrinsics.coeffs, dtype=np.float64)

    def unpack(x: FloatArray) -> tuple[FloatArray, FloatArray]:
        return _from_vec(x[:6]), _from_vec(x[6:])

    def residuals(x: FloatArray) -> FloatArray:
        T_cam_base = invert(_from_vec(x[:6]))
        T_tp = _from_vec(x[6:])
        out = []
        for a, b in zip(T_base_tcp, plates, strict=True):
            T = T_cam_base @ a @ T_tp
            proj, _ = cv2.projectPoints(b.object_points, cv2.Rodrigues(T[:3, :3])[0], T[:3, 3],
                                        K, dist)  # fmt: skip
            out.append((proj.reshape(-1, 2) - b.image_points).ravel())
        return np.concatenate(out)

    fit = least_squares(residuals, np.concatenate([_to_vec(T_base_cam), _to_vec(T_tcp_plate)]),
                        method="lm", x_scale="jac")  # fmt: skip
    if not fit.success:
        raise CalibrationError(f"hand-eye refinement did not converge: {fit.message}")
    return unpack(fit.x)


def _handeye_residuals_m(T_base_tcp: Sequence[FloatArray], plates: Sequence[BoardDetection],
                         intrinsics: PinholeModel, T_base_cam: FloatArray,
                         T_tcp_plate: FloatArray) -> FloatArray:  # fmt: skip
    """Per pose: RMS [m] at the plate of the corners' reprojection errors."""
    K, dist = intrinsics.K, np.asarray(intrinsics.coeffs, dtype=np.float64)
    T_cam_base = invert(T_base_cam)
    out = []
    for a, b in zip(T_base_tcp, plates, strict=True):
        T = T_cam_base @ a @ T_tcp_plate
        P = b.object_points @ T[:3, :3].T + T[:3, 3]
        proj, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K, dist)
        err_px = np.linalg.norm(proj.reshape(-1, 2) - b.image_points, axis=1)
        err_m = err_px * P[:, 2] / K[0, 0]
        out.append(float(np.sqrt(np.mean(err_m**2))))
    return np.asarray(out)


def _to_vec(T: FloatArray) -> FloatArray:
    """A rigid transform as (rotation vector [rad], translation [m])."""
    return np.concatenate([cv2.Rodrigues(T[:3, :3])[0].ravel(), T[:3, 3]])


def _from_vec(x: FloatArray) -> FloatArray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(x[:3], dtype=np.float64))[0]
    T[:3, 3] = x[3:6]
    return T


def run_touch(headset: HeadsetLink, routine: TouchRoutine, tick: Callable[[], None],
              on_event: Callable[[TouchEvent], None],
              should_stop: Callable[[], bool]) -> None:  # fmt: skip
    """Feed ``routine`` the headset's samples until every point is in or ``should_stop()``.

    tick: called before each read (steps a stepped mock world; a no-op with real devices)."""
    while not routine.done and not should_stop():
        tick()
        sample = headset.read_next(timeout_s=0.1)
        if sample is None:
            continue
        event = routine.feed(sample)
        if event is not None:
            on_event(event)
