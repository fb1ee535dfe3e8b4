"""Camera models of the mock world: RealSense-like external RGB-D camera (intrinsics, depth noise,
holes, quantisation) and the headset's passthrough camera, plus JPEG encoding."""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

from hal.mock.render import F32, Camera
from hal.types import CameraIntrinsics

#: Depth units of the mock RealSense [m per count] (the D4xx default).
DEPTH_SCALE = 0.001
#: D435 depth range [m]: nearer than MIN or farther than MAX reads 0 (no data).
DEPTH_MIN_M, DEPTH_MAX_M = 0.28, 4.0
#: Stereo depth error model (Intel's): RMS_z = z^2 * subpixel / (focal_px * baseline) [m], with
#: the subpixel RMS [px] of the disparity, the depth imagers' focal length at 640 wide [px] and
#: the D435's baseline [m].
STEREO_SUBPIXEL, STEREO_FOCAL_PX, STEREO_BASELINE_M = 0.08, 385.0, 0.050
#: Disparity resolution of the D4 stereo engine [px]: depth takes one of the values
#: focal_px * baseline / (k * STEP), so its step grows as z^2 * STEP / (focal_px * baseline).
DISPARITY_STEP_PX = 1.0 / 32.0
#: Side of the census window and of the cost-aggregation box of the stereo matcher [px]: one
#: pixel's disparity error is shared by its neighbours within both, so the mock's error field is
#: white noise filtered by the two boxes in turn (a 13 x 13 triangular kernel).
MATCH_WINDOW_PX = 7
#: Disparity noise RMS [px] before quantisation: with the step's own uniform error
#: (step^2 / 12) the reported disparity's RMS is STEREO_SUBPIXEL.
_SUBPIXEL_BEFORE_STEP = float(np.sqrt(STEREO_SUBPIXEL**2 - DISPARITY_STEP_PX**2 / 12.0))
#: Head frame (x forward, y left, z up) -> optical frame (z forward, x right, y down).
HEAD_TO_OPTICAL = np.array(
    [[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)
#: The passthrough camera's optical frame in the head frame (T_head_cam), as a Quest reports it:
#: 2 cm ahead of the head origin, 3.2 cm to the right, 1 cm down, looking straight ahead.
EGO_T_HEAD_CAM = HEAD_TO_OPTICAL.copy()
EGO_T_HEAD_CAM[:3, 3] = (0.02, -0.032, -0.01)
EGO_T_HEAD_CAM.setflags(write=False)


@lru_cache(maxsize=8)
def external_camera(width: int, height: int) -> Camera:
    """D435 colour stream intrinsics (69 deg horizontal FOV), scaled to ``width`` x ``height``."""
    f = 0.9615 * width  # 615.4 px at 640 wide
    return Camera(CameraIntrinsics(width, height, f, f, width / 2 - 0.7, height / 2 + 1.3))


@lru_cache(maxsize=8)
def egocentric_camera(width: int, height: int) -> Camera:
    """Quest 3 passthrough-like view: 90 deg horizontal FOV."""
    f = 0.5 * width
    return Camera(CameraIntrinsics(width, height, f, f, width / 2, height / 2))


def realsense_depth(depth_m: F32, rng: np.random.Generator | None) -> NDArray[np.uint16]:
    """Quantised uint16 depth (DEPTH_SCALE units) from ideal depth [m], with D435-like artefacts
    when ``rng`` is given: range-dependent noise, out-of-range dropouts, invalid bands on the
    left of near-to-far edges (the stereo occlusion shadow) and speckle holes.

    The noise is a stereo matcher's: an error of STEREO_SUBPIXEL px RMS added to the disparity,
    spatially correlated over the matching windows (``_bank``), then the disparity is
    quantised to DISPARITY_STEP_PX, so depth [m] has Intel's RMS z^2 * subpixel / (f * baseline)
    and takes only the values f * baseline / (k * step) (before the 1 mm rounding)."""
    z = depth_m
    valid = (z > DEPTH_MIN_M) & (z < DEPTH_MAX_M)
    if rng is not None:
        fb_steps = STEREO_FOCAL_PX * STEREO_BASELINE_M / DISPARITY_STEP_PX  # [steps m]
        noise = _noise(rng, z.shape, matching=True)
        steps = np.maximum(z, DEPTH_MIN_M)  # disparity in steps, in place (float32):
        np.divide(fb_steps, steps, out=steps)
        steps += noise * np.float32(_SUBPIXEL_BEFORE_STEP / DISPARITY_STEP_PX)
        np.maximum(np.rint(steps, out=steps), 1.0, out=steps)
        z = np.divide(fb_steps, steps, out=steps)
        # occlusion shadow: the far side of a depth step, left of the near object, has no match
        step = np.zeros_like(valid)
        jump = (depth_m[:, 1:] - depth_m[:, :-1]) < -0.04  # far -> near going right
        step[:, :-1] = jump
        shadow = cv2.dilate(step.astype(np.uint8), np.ones((1, 7), np.uint8), anchor=(6, 0))
        valid &= shadow == 0
        holes = _noise(rng, z.shape) > 2.9  # ~0.2 % of pixels, grown into small blobs
        holes = cv2.dilate(holes.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        valid &= ~holes
    valid &= (z > DEPTH_MIN_M) & (z < DEPTH_MAX_M)  # noise may push a return out of range
    counts = np.where(valid, np.rint(z / DEPTH_SCALE), 0.0)
    return np.clip(counts, 0, 65535).astype(np.uint16)


def _noise(rng: np.random.Generator, shape: tuple[int, ...], matching: bool = False) -> F32:
    """Unit-RMS normal noise of ``shape``: a random window of a cached bank (fast, seeded), white,
    or with ``matching`` correlated like a stereo matcher's disparity error (``_bank``)."""
    h, w = int(shape[0]), int(shape[1])
    i = int(rng.integers(0, h))
    j = int(rng.integers(0, w))
    out: F32 = _bank(h, w, matching)[i : i + h, j : j + w]
    return out


@lru_cache(maxsize=8)
def _bank(h: int, w: int, matching: bool) -> F32:
    """(2h, 2w) standard normal noise, read-only; with ``matching``, white noise filtered by the
    census window and then by the cost-aggregation box (MATCH_WINDOW_PX square each), rescaled
    to zero mean and unit RMS."""
    noise = np.random.default_rng(12346 if matching else 12345).standard_normal((2 * h, 2 * w))
    if matching:
        k = (MATCH_WINDOW_PX, MATCH_WINDOW_PX)
        smooth = np.asarray(cv2.boxFilter(cv2.boxFilter(noise, -1, k), -1, k), np.float64)
        noise = (smooth - smooth.mean()) / smooth.std()
    bank: F32 = noise.astype(np.float32)
    bank.setflags(write=False)
    return bank


def color_effects(rng: np.random.Generator | None) -> Callable[[F32], None]:
    """In-place sensor effects on a float RGB image: a slight vignette and ~2 levels of noise."""

    def apply(color: F32) -> None:
        h, w = color.shape[:2]
        color *= _vignette(h, w)[..., None]
        if rng is not None:
            color += 2.0 * _noise(rng, (h, w))[..., None]

    return apply


@lru_cache(maxsize=4)
def _vignette(h: int, w: int) -> F32:
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((x - w / 2) / (w / 2)) ** 2 + ((y - h / 2) / (h / 2)) ** 2
    return (1.0 - 0.12 * r2).astype(np.float32)


def colorize_depth(
    depth: NDArray[np.uint16], scale: float, max_m: float = 2.5
) -> NDArray[np.uint8]:
    """RGB visualisation of a depth image (turbo colour map, black = no data)."""
    z = depth.astype(np.float32) * scale
    u8 = np.clip(255.0 * (1.0 - z / max_m), 0, 255).astype(np.uint8)
    rgb = cv2.cvtColor(cv2.applyColorMap(u8, cv2.COLORMAP_TURBO), cv2.COLOR_BGR2RGB)
    rgb[depth == 0] = 0
    return rgb.astype(np.uint8, copy=False)  # opencv 5's stubs type it as any numeric array
