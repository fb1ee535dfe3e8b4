"""The printed calibration board: an OpenCV ChArUco board with numbered touch rings in its margin.

Frames (metres):
- ``board``: OpenCV's ChArUco object-point frame. Origin at the first outer corner of the
  chessboard (top left of the printed sheet as it comes out of the printer), x along
  ``squares_x`` (to the right on the sheet), y along ``squares_y`` (down the sheet), z = x × y,
  i.e. pointing INTO the board (down into the table when the sheet lies face up). The printed
  surface is z = 0.
- ``plate``: the hand-eye plate's frame (a small ChArUco on the gripper), the same convention:
  origin at the first outer corner of its chessboard, z into the plate.

The same function draws the printable sheet and the texture the mock world renders, so the mock's
board is exactly the one a user prints. Detection runs OpenCV's ``CharucoDetector`` and a PnP with
the camera's own intrinsics.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np
from numpy.typing import NDArray

from core.poses import FloatArray
from core.rigid_fit import CalibrationError

#: The tracked index-tip joint is the fingertip's centre; touching the sheet puts it this far [m]
#: above the surface, along the board normal: at ``p_board + (0, 0, -FINGERTIP_RADIUS_M)``.
FINGERTIP_RADIUS_M = 0.008
#: A board pose needs at least this share of the board's inner corners seen: a partly hidden
#: board still gives a pose, but one biased by the smaller spread, which is no calibration.
MIN_CORNER_FRACTION = 0.6
#: A detection whose corners reproject worse than this [px RMS] is refused (blur, bad intrinsics).
MAX_REPROJECTION_PX = 2.0


#: A gripper plate pose needs at least this many of its inner corners seen (not on one line).
MIN_PLATE_CORNERS = 4


#: The aruco dictionaries a board or plate may use: name -> (OpenCV id, number of markers).
_DICTIONARIES = {
    "DICT_4X4_50": (cv2.aruco.DICT_4X4_50, 50), "DICT_4X4_100": (cv2.aruco.DICT_4X4_100, 100),
    "DICT_5X5_100": (cv2.aruco.DICT_5X5_100, 100), "DICT_6X6_250": (cv2.aruco.DICT_6X6_250, 250),
}


def _check_chessboard(owner: str, dictionary: str, squares: tuple[int, int], square_m: float,
                      marker_m: float) -> None:  # fmt: skip
    """The checks a ChArUco layout (board or plate) must pass; errors name ``owner``."""
    if dictionary not in _DICTIONARIES:
        raise ValueError(f"{owner}.dictionary {dictionary!r} is not one of "
                         f"{sorted(_DICTIONARIES)}")  # fmt: skip
    if min(squares) < 3:
        raise ValueError(f"{owner} needs >= 3x3 squares, got {squares[0]}x{squares[1]}")
    if not 0.0 < marker_m < square_m:
        raise ValueError(f"{owner}.marker_m ({marker_m}) must be in (0, square_m={square_m})")


class BoardNotFound(CalibrationError):  # noqa: N818 (the contract's name, issue 15)
    """No usable board (or plate) pose in an image; the message says why."""


class PinholeModel(Protocol):
    """What detection needs of a camera model (``hal.types.CameraIntrinsics`` is one):
    K (3x3 [px]) and the Brown-Conrady distortion coefficients."""

    @property
    def K(self) -> FloatArray: ...

    @property
    def coeffs(self) -> tuple[float, ...]: ...


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board and the sheet it is printed on.

    dictionary: an OpenCV aruco dictionary name (``cv2.aruco.DICT_*``). squares_x, squares_y:
    chessboard squares along x and y. square_m, marker_m: square side and marker side [m].
    margin_m: white margin around the squares [m], where the touch rings are printed.
    """

    dictionary: str = "DICT_4X4_50"
    squares_x: int = 5
    squares_y: int = 7
    square_m: float = 0.030
    marker_m: float = 0.022
    margin_m: float = 0.025

    def __post_init__(self) -> None:
        _check_chessboard("BoardSpec", self.dictionary, (self.squares_x, self.squares_y),
                          self.square_m, self.marker_m)  # fmt: skip
        if self.margin_m < 0.015:
            raise ValueError(f"BoardSpec.margin_m ({self.margin_m}) must be >= 0.015 m: the touch "
                             "rings are printed there")  # fmt: skip

    @property
    def size_m(self) -> tuple[float, float]:
        """Width and height [m] of the whole printed sheet, margin included."""
        return (self.squares_x * self.square_m + 2 * self.margin_m,
                self.squares_y * self.square_m + 2 * self.margin_m)  # fmt: skip

    @property
    def n_corners(self) -> int:
        """Inner chessboard corners, the points a detection can find."""
        return (self.squares_x - 1) * (self.squares_y - 1)

    @property
    def min_corners(self) -> int:
        """Corners a detection must see for a pose (MIN_CORNER_FRACTION of all)."""
        return math.ceil(MIN_CORNER_FRACTION * self.n_corners)


#: Fits on an A4 sheet: 5x7 squares of 30 mm, 22 mm markers, 25 mm margin (200 x 260 mm).
DEFAULT_BOARD = BoardSpec()


@dataclass(frozen=True)
class PlateSpec:
    """The small ChArUco plate on the gripper for hand-eye calibration.

    dictionary: aruco dictionary name; squares_x, squares_y: chessboard squares; square_m,
    marker_m: square and marker side [m]; first_id: its markers are ids first_id, first_id + 1,
    ... (kept clear of the table board's ids, 0 up); quiet_m: white border [m] around the
    squares (the plate's edge). Its ``(squares_x - 1) * (squares_y - 1)`` inner corners are
    chessboard saddle points, located to a small fraction of a pixel even when small.
    """

    dictionary: str = "DICT_4X4_50"
    squares_x: int = 4
    squares_y: int = 3
    square_m: float = 0.020
    marker_m: float = 0.015
    first_id: int = 40
    quiet_m: float = 0.005

    def __post_init__(self) -> None:
        _check_chessboard("PlateSpec", self.dictionary, (self.squares_x, self.squares_y),
                          self.square_m, self.marker_m)  # fmt: skip
        size = _DICTIONARIES[self.dictionary][1]
        if self.first_id < 0 or self.first_id + self.n_markers > size:
            raise ValueError(f"PlateSpec ids {self.first_id}..{self.first_id + self.n_markers - 1}"
                             f" are not all in {self.dictionary} (0..{size - 1})")  # fmt: skip
        if self.quiet_m < 0.0:
            raise ValueError(f"PlateSpec.quiet_m ({self.quiet_m}) must be >= 0")

    @property
    def n_markers(self) -> int:
        """Markers on the plate (in the white squares)."""
        return self.squares_x * self.squares_y // 2

    @property
    def n_corners(self) -> int:
        """Inner chessboard corners, the points a detection can find."""
        return (self.squares_x - 1) * (self.squares_y - 1)

    @property
    def size_m(self) -> tuple[float, float]:
        """Width and height [m] of the plate, quiet border included."""
        return (self.squares_x * self.square_m + 2 * self.quiet_m,
                self.squares_y * self.square_m + 2 * self.quiet_m)  # fmt: skip

    @property
    def corners_m(self) -> FloatArray:
        """The inner corners (n_corners, 3) in the plate frame [m], in OpenCV's ChArUco id
        order (row by row along x)."""
        return np.asarray(_plate_charuco(self).getChessboardCorners(), dtype=np.float64)


#: 4x3 squares of 20 mm, 15 mm markers (ids 40-45), 5 mm border: a 90 x 70 mm plate, about the
#: side of a 2F-85 class gripper body, with 6 corners.
GRIPPER_PLATE = PlateSpec()


@dataclass(frozen=True)
class TouchPoint:
    """A numbered ring printed on the sheet. name: "1".."N"; label: where it is, for a person;
    p_board: the ring's centre in the board frame (3,) [m], z = 0."""

    name: str
    label: str
    p_board: FloatArray


@dataclass(frozen=True)
class BoardDetection:
    """A board (or plate) pose found in one image.

    T_cam_board: the board (plate) frame in the camera's optical frame (4x4 [m]). n_corners:
    points used. reprojection_rms_px: RMS reprojection error of those points [px].
    image_points: (n, 2) [px], the corners found; object_points: (n, 3) [m], the same corners
    in the board (plate) frame.
    """

    T_cam_board: FloatArray
    n_corners: int
    reprojection_rms_px: float
    image_points: FloatArray
    object_points: FloatArray


def touch_points(spec: BoardSpec = DEFAULT_BOARD) -> tuple[TouchPoint, ...]:
    """The rings to touch, 1..5: the four margin corners and one on the left edge (it breaks the
    symmetry, so a swapped order shows up as a large residual instead of a wrong fit)."""
    w = spec.squares_x * spec.square_m
    h = spec.squares_y * spec.square_m
    c = spec.margin_m / 2
    where = (("top left", -c, -c), ("top right", w + c, -c), ("bottom right", w + c, h + c),
             ("bottom left", -c, h + c), ("left edge", -c, 0.6 * h))  # fmt: skip
    return tuple(
        TouchPoint(str(i), f"ring {i}, {label}", np.array([x, y, 0.0]))
        for i, (label, x, y) in enumerate(where, start=1)
    )


def texture_origin_m(spec: BoardSpec = DEFAULT_BOARD) -> tuple[float, float]:
    """Board coordinates (x0, y0) [m] of the sheet's top-left corner: texture pixel (u, v)'s
    centre is the board point (x0 + (u + 0.5) / px_per_m, y0 + (v + 0.5) / px_per_m, 0)."""
    return (-spec.margin_m, -spec.margin_m)


def board_texture(spec: BoardSpec = DEFAULT_BOARD, px_per_m: float = 4000.0) -> NDArray[np.uint8]:
    """The whole printed sheet as a grayscale image (H, W) at ``px_per_m`` pixels per metre:
    the ChArUco squares, the numbered touch rings and a scale note. Printed at that scale
    (px_per_m / 39.37 dpi) its squares measure ``spec.square_m``."""
    if not px_per_m > 0:
        raise ValueError(f"px_per_m must be > 0, got {px_per_m}")
    sheet = _charuco_image(_charuco(spec), spec.square_m, spec.size_m, px_per_m,
                           texture_origin_m(spec))  # fmt: skip
    _draw_rings(sheet, spec, px_per_m)
    return sheet


def plate_origin_m(plate: PlateSpec = GRIPPER_PLATE) -> tuple[float, float]:
    """Plate coordinates (x0, y0) [m] of the plate's top-left edge (the quiet border's corner):
    the origin of ``plate_texture`` in the convention of ``texture_origin_m``."""
    return (-plate.quiet_m, -plate.quiet_m)


def plate_texture(plate: PlateSpec = GRIPPER_PLATE, px_per_m: float = 4000.0) -> NDArray[np.uint8]:
    """The gripper plate (squares and quiet border) as a grayscale image (H, W) at
    ``px_per_m``, origin ``plate_origin_m``; printed at px_per_m / 39.37 dpi its squares measure
    ``plate.square_m``."""
    if not px_per_m > 0:
        raise ValueError(f"px_per_m must be > 0, got {px_per_m}")
    return _charuco_image(_plate_charuco(plate), plate.square_m, plate.size_m, px_per_m,
                          plate_origin_m(plate))  # fmt: skip


def _charuco_image(board: cv2.aruco.CharucoBoard, square_m: float, size_m: tuple[float, float],
                   px_per_m: float, origin: tuple[float, float]) -> NDArray[np.uint8]:  # fmt: skip
    """The ChArUco squares drawn finely, resampled onto a white sheet of ``size_m`` at
    ``px_per_m`` whose top-left edge is the board point ``origin``."""
    sx, sy = board.getChessboardSize()
    hi_sq = max(math.ceil(square_m * px_per_m), 60)
    hi = np.asarray(board.generateImage((sx * hi_sq, sy * hi_sq), marginSize=0, borderBits=1),
                    dtype=np.uint8)  # fmt: skip
    return _resample(hi, hi_sq / square_m, (0.0, 0.0), size_m, px_per_m, origin)


def texture_homography(px_per_m: float, origin_m: tuple[float, float], K: FloatArray,
                       T_cam_plane: FloatArray) -> FloatArray:  # fmt: skip
    """3x3 homography from texture pixel indices (u, v) to image pixels of a pinhole camera K
    (distortion-free) seeing the plane (board or marker frame) at T_cam_plane; for
    ``cv2.warpPerspective`` of a texture drawn with that ``px_per_m`` and origin."""
    A = np.array([[1 / px_per_m, 0.0, origin_m[0] + 0.5 / px_per_m],
                  [0.0, 1 / px_per_m, origin_m[1] + 0.5 / px_per_m], [0.0, 0.0, 1.0]])  # fmt: skip
    P = np.column_stack((T_cam_plane[:3, 0], T_cam_plane[:3, 1], T_cam_plane[:3, 3]))
    return np.asarray(K @ P @ A, dtype=np.float64)


def detect_board(image: NDArray[np.uint8], intrinsics: PinholeModel,
                 spec: BoardSpec = DEFAULT_BOARD) -> BoardDetection:  # fmt: skip
    """The board's pose in one image (grayscale HxW, or HxWx3 RGB).

    Raises BoardNotFound when no marker is seen, fewer than ``spec.min_corners`` corners are
    found (board partly hidden or too small), the corners lie on one line, or they reproject
    worse than MAX_REPROJECTION_PX.
    """
    return _detect_charuco(image, intrinsics, _charuco(spec), spec.min_corners, "board",
                           "is the board in view, lit and in focus?",
                           "the board is partly hidden or too small in the image")  # fmt: skip


def detect_plate(image: NDArray[np.uint8], intrinsics: PinholeModel,
                 plate: PlateSpec = GRIPPER_PLATE) -> BoardDetection:  # fmt: skip
    """The gripper plate's pose in one image (``T_cam_board`` holds T_cam_plate) from its inner
    corners; raises BoardNotFound when none of its markers is seen or fewer than
    MIN_PLATE_CORNERS corners are found."""
    return _detect_charuco(image, intrinsics, _plate_charuco(plate), MIN_PLATE_CORNERS,
                           "gripper plate", "does the plate face the camera?",
                           "the plate is partly hidden, too oblique or too far")  # fmt: skip


def _detect_charuco(image: NDArray[np.uint8], intrinsics: PinholeModel,
                    board: cv2.aruco.CharucoBoard, min_corners: int, what: str, hint_none: str,
                    hint_few: str) -> BoardDetection:  # fmt: skip
    gray = _gray(image)
    K, dist = intrinsics.K, np.asarray(intrinsics.coeffs, dtype=np.float64)
    detector = cv2.aruco.CharucoDetector(board, _charuco_params(K, dist), _detector_params())
    corners, ids, _, marker_ids = detector.detectBoard(gray)
    # the detector reports every marker of the dictionary it saw, another board's too
    own = 0 if marker_ids is None else int(np.isin(marker_ids, board.getIds()).sum())
    if own == 0:
        raise BoardNotFound(f"no {what} markers seen: {hint_none}")
    n = 0 if ids is None else len(ids)
    total = len(board.getChessboardCorners())
    if n < min_corners:
        raise BoardNotFound(f"only {n} of {total} {what} corners seen ({own} markers): "
                            f"{hint_few}; need >= {min_corners}")  # fmt: skip
    obj, img = board.matchImagePoints(list(corners), ids)
    return _solve(np.asarray(obj, np.float64).reshape(-1, 3),
                  np.asarray(img, np.float64).reshape(-1, 2), K, dist, f"{what} corners")


def _solve(obj: FloatArray, img: FloatArray, K: FloatArray, dist: FloatArray,
           what: str) -> BoardDetection:  # fmt: skip
    if np.linalg.svd(obj - obj.mean(axis=0), compute_uv=False)[1] < 1e-6:
        raise BoardNotFound(f"the {len(obj)} {what} seen lie on one line: no pose from them")
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise BoardNotFound(f"no pose fits the {len(obj)} {what} seen")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))
    if rms > MAX_REPROJECTION_PX:
        raise BoardNotFound(f"the {what} reproject {rms:.1f} px RMS (max {MAX_REPROJECTION_PX}): "
                            "blurred image or wrong camera intrinsics")  # fmt: skip
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.ravel()
    return BoardDetection(T, len(obj), rms, img, obj)


def _gray(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    arr = np.asarray(image)
    if arr.dtype != np.uint8 or arr.ndim not in (2, 3):
        raise ValueError(f"image must be uint8 HxW or HxWx3, got {arr.dtype} {arr.shape}")
    return arr if arr.ndim == 2 else np.asarray(cv2.cvtColor(arr, cv2.COLOR_RGB2GRAY), np.uint8)


def _resample(src: NDArray[np.uint8], src_px_per_m: float, src_origin: tuple[float, float],
              size_m: tuple[float, float], px_per_m: float,
              origin: tuple[float, float]) -> NDArray[np.uint8]:  # fmt: skip
    """Draw ``src`` (pixel (i, j) centred at src_origin + ((i, j) + 0.5) / src_px_per_m) into a
    white image of size_m at px_per_m whose pixel centres follow the same convention."""
    s = src_px_per_m / px_per_m
    M = np.array([[s, 0.0, (origin[0] - src_origin[0] + 0.5 / px_per_m) * src_px_per_m - 0.5],
                  [0.0, s, (origin[1] - src_origin[1] + 0.5 / px_per_m) * src_px_per_m - 0.5]])
    size = (round(size_m[0] * px_per_m), round(size_m[1] * px_per_m))
    interp = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    out = cv2.warpAffine(src, M, size, flags=interp, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=255)  # fmt: skip
    return np.asarray(out, dtype=np.uint8)


def _draw_rings(sheet: NDArray[np.uint8], spec: BoardSpec, px_per_m: float) -> None:
    x0, y0 = texture_origin_m(spec)

    def px(x: float, y: float) -> tuple[int, int]:
        return (round((x - x0) * px_per_m - 0.5), round((y - y0) * px_per_m - 0.5))

    thick = max(1, round(0.0008 * px_per_m))
    font = cv2.FONT_HERSHEY_SIMPLEX
    scale = 0.004 * px_per_m / 22.0  # Hershey simplex capitals are ~22 px tall at scale 1
    w = spec.squares_x * spec.square_m
    for p in touch_points(spec):
        x, y = float(p.p_board[0]), float(p.p_board[1])
        cv2.circle(sheet, px(x, y), round(0.005 * px_per_m), 0, thick, cv2.LINE_AA)
        cv2.circle(sheet, px(x, y), max(1, round(0.001 * px_per_m)), 0, -1, cv2.LINE_AA)
        dx = 0.007 if x < w / 2 else -0.010
        cv2.putText(sheet, p.name, px(x + dx, y + 0.002), font, scale, 0, thick, cv2.LINE_AA)
    h = spec.squares_y * spec.square_m
    note = (f"square {spec.square_m * 1000:.1f} mm  {spec.squares_x}x{spec.squares_y} "
            f"{spec.dictionary.removeprefix('DICT_')}  print at 100%")  # fmt: skip
    small = 0.6 * scale
    cv2.putText(sheet, note, px(0.02, h + spec.margin_m / 2 + 0.0012), font, small, 0,
                max(1, thick // 2), cv2.LINE_AA)  # fmt: skip
    cv2.putText(sheet, "ARMimic calibration board", px(0.03, -spec.margin_m / 2 + 0.0012), font,
                small, 0, max(1, thick // 2), cv2.LINE_AA)  # fmt: skip


@functools.lru_cache(maxsize=8)
def _dictionary(name: str) -> cv2.aruco.Dictionary:
    return cv2.aruco.getPredefinedDictionary(_DICTIONARIES[name][0])


@functools.lru_cache(maxsize=8)
def _charuco(spec: BoardSpec) -> cv2.aruco.CharucoBoard:
    return cv2.aruco.CharucoBoard((spec.squares_x, spec.squares_y), spec.square_m, spec.marker_m,
                                  _dictionary(spec.dictionary))  # fmt: skip


@functools.lru_cache(maxsize=8)
def _plate_charuco(plate: PlateSpec) -> cv2.aruco.CharucoBoard:
    ids = np.arange(plate.first_id, plate.first_id + plate.n_markers, dtype=np.int32)
    return cv2.aruco.CharucoBoard((plate.squares_x, plate.squares_y), plate.square_m,
                                  plate.marker_m, _dictionary(plate.dictionary), ids)  # fmt: skip


def _charuco_params(K: FloatArray, dist: FloatArray) -> cv2.aruco.CharucoParameters:
    params = cv2.aruco.CharucoParameters()
    params.cameraMatrix = K
    params.distCoeffs = dist
    params.minMarkers = 1
    return params


def _detector_params() -> cv2.aruco.DetectorParameters:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return params
