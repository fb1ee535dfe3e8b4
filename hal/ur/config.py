"""Configuration of the UR backend (``[hal.robot] type = "ur"``)."""

from __future__ import annotations

import ipaddress
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from hal.errors import ConfigError
from hal.registry import ROBOTS

if TYPE_CHECKING:
    from hal.mock.world import MockWorld
    from hal.ur.robot import URRobot

#: Ports of a UR controller; ur_rtde's clients use these fixed numbers.
RTDE_PORT, DASHBOARD_PORT, SCRIPT_PORT = 30004, 29999, 30003


def _check_range(name: str, value: float, low: float, high: float, unit: str) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{name}: must be a number in [{low}, {high}] {unit}, got {value!r}")
    if not low <= value <= high:
        raise ConfigError(f"{name}: {value} {unit} is outside [{low}, {high}] {unit}")


@ROBOTS.register("ur")
@dataclass(frozen=True)
class URConfig:
    """A UR3e reached over RTDE; the control loop runs in a process of its own.

    host: controller IP address or host name (ports are fixed: RTDE 30004, dashboard 29999,
    script 30003). frequency [Hz]: RTDE and servo loop rate, 125 or 500 (e-Series).
    lookahead_time [s] in [0.03, 0.2] and gain in [100, 2000]: servoJ smoothing.
    max_step_rad [rad]: largest change of any joint per servo_j command (from the measured q).
    servo_interp_max_s [s]: a new servo target is reached over the interval since the previous
    target, at most this long (the controller interpolates between the targets it is given).
    move_speed [rad/s], move_acceleration [rad/s^2]: moveJ defaults and upper bounds.
    stop_deceleration [rad/s^2]: stopJ deceleration.
    gripper_output: standard digital output (0-7) wired to the gripper's close input; None (or
    -1 in TOML) for no gripper. gripper_close_high: the output level that closes it.
    connect_timeout_s [s]: how long connecting may take before DeviceConnectionError.
    """

    type: str = "ur"
    host: str = ""
    frequency: float = 125.0
    lookahead_time: float = 0.1
    gain: float = 300.0
    max_step_rad: float = 0.1
    servo_interp_max_s: float = 0.2
    move_speed: float = 1.05
    move_acceleration: float = 1.4
    stop_deceleration: float = 2.0
    gripper_output: int | None = 0
    gripper_close_high: bool = True
    connect_timeout_s: float = 15.0

    def __post_init__(self) -> None:
        if self.type != "ur":
            raise ConfigError(f"type: expected 'ur', got {self.type!r}")
        if not isinstance(self.host, str) or not self.host.strip():
            raise ConfigError("host: required, the controller's IP address (e.g. '192.168.1.10')")
        if self.host[0].isdigit():
            try:
                ipaddress.ip_address(self.host)
            except ValueError as exc:
                raise ConfigError(f"host: {self.host!r} is not a valid IP address") from exc
        if self.frequency not in (125, 500):
            raise ConfigError(f"frequency: must be 125 or 500 Hz, got {self.frequency!r}")
        _check_range("lookahead_time", self.lookahead_time, 0.03, 0.2, "s")
        _check_range("gain", self.gain, 100, 2000, "")
        _check_range("max_step_rad", self.max_step_rad, 1e-4, 0.5, "rad")
        _check_range("servo_interp_max_s", self.servo_interp_max_s, 0.0, 1.0, "s")
        _check_range("move_speed", self.move_speed, 0.01, 3.14, "rad/s")
        _check_range("move_acceleration", self.move_acceleration, 0.01, 40.0, "rad/s^2")
        _check_range("stop_deceleration", self.stop_deceleration, 0.1, 40.0, "rad/s^2")
        _check_range("connect_timeout_s", self.connect_timeout_s, 0.1, 120.0, "s")
        if self.gripper_output == -1:
            object.__setattr__(self, "gripper_output", None)
        if self.gripper_output is not None and (
            isinstance(self.gripper_output, bool)
            or not isinstance(self.gripper_output, int)
            or not 0 <= self.gripper_output <= 7
        ):
            raise ConfigError(
                "gripper_output: a standard digital output 0-7 or absent, "
                f"got {self.gripper_output!r}"
            )

    def build(self, world: MockWorld | None) -> URRobot:
        """The arm (ur_rtde is imported when it connects); world is not used."""
        from hal.ur.robot import URRobot

        return URRobot(self)
