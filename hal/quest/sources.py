"""What a HeadsetSimulator plays: any object yielding HeadsetSamples (mock operator, a script).

A ``SampleSource`` advances by ``dt`` [s] per sample, may give egocentric JPEGs, and hears the
feedback the console sends back (``hal.types.Feedback``). ``as_source`` adapts a MockWorld
(``WorldSource``) or a plain callable.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from hal.types import HAND_JOINT_NAMES, ControllerState, EgocentricImage, Feedback, HeadsetSample

if TYPE_CHECKING:
    from hal.mock.world import MockWorld


@runtime_checkable
class SampleSource(Protocol):
    """A headset's data: one sample per call, images on demand, feedback back in."""

    def next_sample(self, dt: float) -> HeadsetSample | None:
        """Advance ``dt`` [s] and return the sample there (poses in ``track``), None when done."""

    def next_image(self) -> EgocentricImage | bytes | None:
        """An egocentric JPEG now (or None)."""

    def on_feedback(self, feedback: Feedback) -> None:
        """The console's feedback (decoded by ``hal.quest.feedback.decode_feedback``)."""


class WorldSource:
    """The mock operator of a ``hal.mock.MockWorld``: steps the world, plays its headset.

    looping: when the operator's episode ends, restart the world with the next seed (a new
    set-up: its own base and camera poses) instead of ending the stream."""

    def __init__(self, world: MockWorld, looping: bool = False) -> None:
        self.world = world
        self.looping = looping

    def next_sample(self, dt: float) -> HeadsetSample | None:
        self.world.step(dt)
        if self.world.operator.done:
            if not self.looping:
                return None
            self.world.reset(self.world.seed + 1)
            self.world.step(dt)
        return self.world.headset_sample()

    def next_image(self) -> EgocentricImage | bytes | None:
        image: EgocentricImage | bytes | None = self.world.render_egocentric()
        return image

    def on_feedback(self, feedback: Feedback) -> None:
        self.world.operator.on_feedback(feedback)


class CallableSource:
    """Wraps ``fn(dt) -> HeadsetSample | None``; no images; feedback to an optional callback."""

    def __init__(
        self,
        fn: Callable[[float], HeadsetSample | None],
        on_feedback: Callable[[Feedback], None] | None = None,
    ) -> None:
        self.fn = fn
        self._on_feedback = on_feedback

    def next_sample(self, dt: float) -> HeadsetSample | None:
        return self.fn(dt)

    def next_image(self) -> EgocentricImage | bytes | None:
        return None

    def on_feedback(self, feedback: Feedback) -> None:
        if self._on_feedback is not None:
            self._on_feedback(feedback)


def as_source(obj: Any) -> SampleSource:
    """A SampleSource from a source, a MockWorld-like object, or a callable."""
    from hal.mock.world import MockWorld  # late: the mock world is a heavy import

    if isinstance(obj, SampleSource):
        return obj
    if isinstance(obj, MockWorld):
        return WorldSource(obj)
    if callable(obj):
        return CallableSource(obj)
    raise TypeError(f"{type(obj).__name__} is not a sample source, MockWorld or callable")


def _jpeg_frames(n: int, width: int, height: int) -> list[bytes]:
    import cv2  # opencv-python-headless is a core dependency; imported late, only for images

    frames = []
    yy, xx = np.mgrid[0:height, 0:width]
    for i in range(n):
        img = np.stack(
            [(xx + 8 * i) % 256, (yy + 4 * i) % 256, ((xx ^ yy) + 16 * i) % 256], axis=-1
        ).astype(np.uint8)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 80])
        assert ok
        frames.append(buf.tobytes())
    return frames


class ScriptedOperator:
    """A synthetic operator: the right wrist circles 0.45 m ahead of the head, X/Y toggled.

    Deterministic; the stand-in for the mock world in link tests and the link benchmark.
    seconds: None runs forever. image_size: (width, height) of the JPEG frames [px].
    """

    def __init__(
        self, seconds: float | None = None, image_size: tuple[int, int] = (640, 480)
    ) -> None:
        self.t = 0.0
        self.seconds = seconds
        self.feedback: list[Feedback] = []
        self._frames = _jpeg_frames(8, *image_size)
        self._n_images = 0
        self._seq = 0

    def _T_head(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, 3] = (0.0, 0.0, 1.6)
        return T

    def next_sample(self, dt: float) -> HeadsetSample | None:
        self.t += dt
        if self.seconds is not None and self.t > self.seconds:
            return None
        self._seq += 1
        a = 2 * math.pi * 0.25 * self.t
        T_wrist = np.eye(4)
        T_wrist[:3, 3] = (0.45, 0.1 * math.cos(a), 1.2 + 0.1 * math.sin(a))
        joints = T_wrist[:3, 3] + 0.01 * np.arange(len(HAND_JOINT_NAMES) * 3).reshape(-1, 3) / 75
        joints[HAND_JOINT_NAMES.index("pinky-finger-tip")] = np.nan
        phase = int(self.t) % 4
        controller = ControllerState(
            trigger=0.5 + 0.5 * math.sin(a), grip=0.0, x=phase == 3, y=phase == 1,
            joystick=(0.0, 0.0),
        )  # fmt: skip
        return HeadsetSample(
            seq=self._seq, headset_t_ns=int(self.t * 1e9), t_ns=0, T_head=self._T_head(),
            T_wrist=T_wrist, hand_joints=joints, hand_confidence=1.0, controller=controller,
        )  # fmt: skip

    def next_image(self) -> EgocentricImage | bytes | None:
        self._n_images += 1
        jpeg = self._frames[self._n_images % len(self._frames)]
        return EgocentricImage(seq=self._n_images, headset_t_ns=int(self.t * 1e9), t_ns=0,
                               jpeg=jpeg, T_head=self._T_head())  # fmt: skip

    def on_feedback(self, feedback: Feedback) -> None:
        if len(self.feedback) < 10_000:
            self.feedback.append(feedback)


def world_source(task: str, seed: int = 0) -> SampleSource:
    """The mock operator of a fresh ``MockWorld`` for ``task`` (e.g. "pickplace"), or "scripted"."""
    if task == "scripted":
        return ScriptedOperator()
    from hal.mock.world import MockWorld, WorldConfig  # late: the mock world is a heavy import

    return WorldSource(MockWorld(WorldConfig(task=task, seed=seed)))
