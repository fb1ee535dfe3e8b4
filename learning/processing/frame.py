"""Processing of one image: mask robot and operator, draw the red line along the acting arm.

The same function serves recordings (virtual robot, human arm) and deployment (real robot): what
differs is only which arm acts (``actor``), so both domains end up looking alike.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from core.camera import View, robot_mask
from learning.processing.geometry import (
    hand_arm_capsules,
    human_red_line,
    robot_capsules,
    robot_red_line,
)
from learning.processing.masks import GeometricSegmenter, Segmenter
from learning.processing.redline import draw_red_line

FloatArray = NDArray[np.float64]

#: Colour masked pixels are filled with (RGB).
MASK_FILL = (0, 0, 0)
ACTORS = ("human", "robot")


@dataclass(frozen=True)
class Scene:
    """What is in front of the cameras at one step (world frame, metres, radians).

    q: robot joint angles (virtual or real) or None; hand_joints (25, 3) or None when not tracked;
    T_world_head / T_world_wrist: 4x4 or None. actor: whose arm gets the red line.
    """

    T_world_base: FloatArray
    T_tool0_tcp: FloatArray
    q: FloatArray | None
    hand_joints: FloatArray | None
    T_world_head: FloatArray | None
    T_world_wrist: FloatArray | None
    actor: str

    def __post_init__(self) -> None:
        if self.actor not in ACTORS:
            raise ValueError(f"actor must be one of {ACTORS}, got {self.actor!r}")


@dataclass(frozen=True)
class ProcessedImage:
    image: NDArray[np.uint8]
    robot_mask: NDArray[np.bool_]
    hand_mask: NDArray[np.bool_]
    red_line: tuple[FloatArray, FloatArray] | None


def _finite(x: FloatArray | None) -> bool:
    return x is not None and bool(np.all(np.isfinite(x)))


def red_line_endpoints(scene: Scene) -> tuple[FloatArray, FloatArray] | None:
    """World endpoints of the acting arm's red line, or None when its pose is unknown."""
    if scene.actor == "robot":
        if not _finite(scene.q):
            return None
        a, b, _ = robot_red_line(scene.q, scene.T_world_base, scene.T_tool0_tcp)  # type: ignore[arg-type]
        return a, b
    if not (_finite(scene.T_world_wrist) and _finite(scene.T_world_head)):
        return None
    a, b, _ = human_red_line(scene.T_world_wrist[:3, 3], scene.T_world_head)  # type: ignore[index,arg-type]
    return a, b


def process_image(
    image: NDArray[np.uint8],
    view: View,
    scene: Scene,
    out_hw: tuple[int, int],
    depth_m: FloatArray | None = None,
    segmenter: Segmenter | None = None,
) -> ProcessedImage:
    """Resize ``image`` (H, W, 3 RGB) to out_hw, black out robot and hand/arm, draw the red line.

    view: the camera of ``image`` at its own size; depth_m (H, W) [m] aligned with it (0 = none).
    """
    return process_image_variants(image, view, scene, out_hw, depth_m, segmenter)[scene.actor]


def process_image_variants(
    image: NDArray[np.uint8],
    view: View,
    scene: Scene,
    out_hw: tuple[int, int],
    depth_m: FloatArray | None = None,
    segmenter: Segmenter | None = None,
    actors: tuple[str, ...] | None = None,
) -> dict[str, ProcessedImage]:
    """``process_image`` with the red line of each actor in ``actors`` (default: the scene's),
    sharing one masking. A recording made with the virtual robot can so also be drawn the way a
    deployment image is (the line along the robot instead of the human arm: training
    augmentation that narrows the human/robot gap); an actor whose line is unknown gets none."""
    if image.shape[:2] != view.hw:
        raise ValueError(f"image is {image.shape[:2]}, its camera model is for {view.hw}")
    actors = actors or (scene.actor,)
    h, w = out_hw
    img = np.asarray(cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA), np.uint8)
    small = view.resized(out_hw)
    depth: FloatArray | None = None
    if depth_m is not None:
        resized = cv2.resize(depth_m.astype(np.float32), (w, h), interpolation=cv2.INTER_NEAREST)
        depth = np.asarray(resized, np.float64)
    rmask = np.zeros(out_hw, bool)
    if _finite(scene.q):
        rmask = robot_mask(small, robot_capsules(scene.q, scene.T_world_base))  # type: ignore[arg-type]
    hmask = np.zeros(out_hw, bool)
    if _finite(scene.hand_joints[0] if scene.hand_joints is not None else None) and _finite(
        scene.T_world_head
    ):
        caps = hand_arm_capsules(scene.hand_joints, scene.T_world_head)  # type: ignore[arg-type]
        hmask = (segmenter or GeometricSegmenter()).hand_mask(img, depth, small, caps)
    img[rmask | hmask] = MASK_FILL
    out = {}
    for actor in actors:
        line = red_line_endpoints(dataclasses.replace(scene, actor=actor))
        drawn = img.copy() if line is None else draw_red_line(img, small, *line)
        out[actor] = ProcessedImage(drawn, rmask, hmask, line)
    return out
