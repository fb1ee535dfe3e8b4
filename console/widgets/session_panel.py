"""Recording state (and, while recording, its achieved rate and missed steps), link health,
camera, robot, base, and the camera calibration (with why the collision check is off, when it
is), one line each."""

from __future__ import annotations

import math

from rich.console import Group
from rich.text import Text

from console.models import LiveStatus
from console.widgets.status_view import StatusView


def recording_line(s: LiveStatus) -> Text:
    minutes, seconds = divmod(int(s.elapsed_s), 60)
    if s.recording:
        word, style = ("● PAUSED", "bold yellow") if s.recording_paused else ("● REC", "bold red")
        line = Text(f"{word} {minutes:02d}:{seconds:02d}", style=style)
    else:
        line = Text("○ not recording", style="dim")
    return line.append(f"   set: {s.episodes_in_set} episode(s)", style="")


def rate_line(s: LiveStatus) -> Text:
    """While recording: the achieved grid rate [Hz] and the grid steps missed (drops)."""
    rate = "—" if s.achieved_rate_hz is None else f"{s.achieved_rate_hz:4.1f}"
    line = Text(f"rate     {rate} Hz  ")
    return line.append(f"{s.missed_steps} missed", style="bold yellow" if s.missed_steps else "")


def link_line(s: LiveStatus) -> Text:
    link = s.link
    if not link.connected:
        return Text("headset  not connected", style="red")
    rtt = "—" if link.rtt_s is None else f"{link.rtt_s * 1000:.0f} ms"
    line = Text(f"headset  {link.rate_hz:4.0f} Hz  rtt {rtt}  ")
    return line.append("STALE" if link.stale else "ok", style="bold red" if link.stale else "green")


def calibration_line(s: LiveStatus) -> Text:
    """Where the camera pose comes from, red when missing or drifted; and, when the depth
    collision check is off, why (episodes recorded now carry that in their metadata)."""
    text = s.calibration.removeprefix("calibration: ")
    line = Text(f"calib    {text}", style="bold red" if s.calibration_alert else "",
                no_wrap=True, overflow="ellipsis")  # fmt: skip
    if s.environment_off is not None:
        line.append(f"\ncollide  OFF: {s.environment_off}", style="bold yellow")
    return line


def base_line(s: LiveStatus) -> Text:
    x, y, z = s.base_xyz
    return Text(f"base     {x:+.2f} {y:+.2f} {z:+.2f} m {math.degrees(s.base_yaw):+.0f}°")


class SessionPanel(StatusView):
    """The session's health at a glance (the recording rate only while recording)."""

    DEFAULT_CSS = "SessionPanel { height: auto; }"

    @staticmethod
    def line_count(s: LiveStatus) -> int:
        """Lines ``render`` draws for ``s`` (the panel's height follows it)."""
        return 5 + s.recording + bool(s.calibration) + (s.environment_off is not None)

    def watch_status(self, old: LiveStatus, new: LiveStatus) -> None:
        """Re-lay out only when the panel gains or loses a line (a repaint otherwise)."""
        if self.line_count(old) != self.line_count(new):
            self.refresh(layout=True)

    def render(self) -> Group:
        s = self.status
        return Group(
            recording_line(s),
            *([rate_line(s)] if s.recording else []),
            link_line(s),
            Text(f"camera   {s.camera_fps:4.1f} fps"),
            Text(f"robot    {s.robot_status}"),
            base_line(s),
            *([calibration_line(s)] if s.calibration else []),
        )
