"""WorldConfig: every setting of the simulated world, validated on construction."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from hal.errors import ConfigError
from hal.mock.tasks import TASKS

MODES = ("human", "robot", "teleop")


@dataclass(frozen=True)
class WorldConfig:
    """Settings of a MockWorld.

    task: 'pickplace' | 'stack'. seed: episode seed (objects, base pose, operator habits, noise).
    mode: 'human' (the operator's hand moves the objects; the robot is virtual) or 'robot' (the
    mock robot's gripper moves them; the operator is not in the scene).
    realtime: advance by a background thread at wall-clock rate (``start``/``stop``) instead of
    explicit ``step``. randomize_colors: draw object colours from a palette. clutter: number of
    distractor boxes on the table. show_robot: draw the robot in the external view (default: in
    robot mode). teleop: the operator's hand drives the mock robot (``sessions.teleop``), whose
    gripper moves the objects; the hand holds nothing and the operator watches the robot's TCP
    (``MockWorld.robot_tcp``). headset_rate_hz: operator sample rate, 72-90 Hz like a Quest 3.
    p_too_fast / p_too_low: per-episode probability that the operator carries once too fast for
    the UR3e / skims the table on its first reach. width/height: image size [px] of both views.
    depth_noise: RealSense-like depth noise and holes (off gives ideal depth). base_jitter_m /
    base_jitter_deg: randomisation of the robot base pose on the table.
    reveal_calibration: hand the true base and camera poses to sessions (``MockWorld.revealed``);
    false keeps them to the world, as real devices do, so a session needs stored calibrations.
    hand_noise_mm: hand-tracking noise of what the headset reports [mm], the standard deviation
    of a per-joint, per-sample Gaussian and of a slowly drifting offset of the whole hand; 0 =
    exact (the operator's true hand).
    setup_seed: every episode keeps the robot base, camera and board poses of this seed's
    first episode (a lab's set-up does not move between takes; only the objects and the
    operator change), so one calibration holds for the whole session. None (default): ``seed``
    when ``reveal_calibration`` is false; otherwise each episode seed jitters the set-up too.
    """

    task: str = "pickplace"
    seed: int = 0
    mode: str = "human"
    realtime: bool = False
    randomize_colors: bool = False
    clutter: int = 0
    show_robot: bool | None = None
    headset_rate_hz: float = 72.0
    p_too_fast: float = 0.1
    p_too_low: float = 0.1
    width: int = 640
    height: int = 480
    depth_noise: bool = True
    base_jitter_m: float = 0.02
    base_jitter_deg: float = 10.0
    reveal_calibration: bool = True
    hand_noise_mm: float = 3.0
    setup_seed: int | None = None

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ConfigError(f"world.task: unknown task {self.task!r}; valid choices: "
                              f"{', '.join(TASKS)}")  # fmt: skip
        if self.mode not in MODES:
            raise ConfigError(f"world.mode: unknown mode {self.mode!r}; valid choices: "
                              f"{', '.join(MODES)}")  # fmt: skip
        _check_type("seed", self.seed, int)
        _check_type("clutter", self.clutter, int)
        _check_type("width", self.width, int)
        _check_type("height", self.height, int)
        for name in ("realtime", "randomize_colors", "depth_noise", "reveal_calibration"):
            _check_type(name, getattr(self, name), bool)
        if self.show_robot is not None:
            _check_type("show_robot", self.show_robot, bool)
        if self.setup_seed is not None:
            _check_type("setup_seed", self.setup_seed, int)
        if not 0 <= self.clutter <= 20:
            raise ConfigError(f"world.clutter: must be in 0..20, got {self.clutter}")
        if not 72.0 <= float(self.headset_rate_hz) <= 90.0:
            raise ConfigError(f"world.headset_rate_hz: must be in [72, 90] Hz, got "
                              f"{self.headset_rate_hz}")  # fmt: skip
        for name in ("p_too_fast", "p_too_low"):
            v = getattr(self, name)
            if not 0.0 <= float(v) <= 1.0:
                raise ConfigError(f"world.{name}: a probability in [0, 1], got {v}")
        if not (64 <= self.width <= 1920 and 48 <= self.height <= 1080):
            raise ConfigError(f"world.width/height: {self.width}x{self.height} outside "
                              "64x48 .. 1920x1080")  # fmt: skip
        if self.base_jitter_m < 0 or self.base_jitter_deg < 0:
            raise ConfigError("world.base_jitter_m / base_jitter_deg: must be >= 0")
        if not 0.0 <= float(self.hand_noise_mm) <= 50.0:
            raise ConfigError(f"world.hand_noise_mm: must be in [0, 50] mm, got "
                              f"{self.hand_noise_mm}")  # fmt: skip

    @property
    def fixed_setup_seed(self) -> int | None:
        """The seed whose set-up (base, camera, board) every episode keeps; None: each
        episode's own."""
        if self.setup_seed is not None:
            return self.setup_seed
        return None if self.reveal_calibration else self.seed

    @property
    def robot_visible(self) -> bool:
        return self.mode != "human" if self.show_robot is None else self.show_robot

    @staticmethod
    def from_dict(data: dict[str, Any], where: str = "[hal.world]") -> WorldConfig:
        """Build from a TOML table; unknown fields raise ConfigError naming the valid ones."""
        names = [f.name for f in dataclasses.fields(WorldConfig)]
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise ConfigError(f"{where}: unknown field(s) {', '.join(unknown)}; valid fields: "
                              f"{', '.join(names)}")  # fmt: skip
        try:
            return WorldConfig(**data)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from exc


def _check_type(name: str, value: object, kind: type) -> None:
    # bool is an int subclass; a TOML `seed = true` must not pass as seed 1
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise ConfigError(f"world.{name}: expected {kind.__name__}, got {value!r}")
