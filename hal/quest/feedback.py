"""Feedback (console → headset): the Python dict the session engine hands over and its v1 frame.

Feedback dict keys (all optional; see docs/protocol.md "feedback"):
  q              6 joint angles of the virtual UR3e [rad] (array-like), or None
  state          "tracking" | "infeasible" | "awaiting_realign" | "stale" (str or enum)
  reason         why infeasible (FeasibilityReason value) or None
  solution_index IK solution shown, 0-based (sent as k = index + 1); n_solutions: how many exist
  recording      bool, or "idle" | "recording" | "paused"
  T_track_base   4x4 pose of the robot base in the headset's ``track`` frame [m], or None
  held_T_world_tcp  4x4 TCP pose the robot holds while the hand must come back to it, in the
                 headset's ``track`` frame [m] (the mock headset's world *is* its track frame)
  gripper        gripper opening in [0, 1] (1 = open), or None
  text           short status line for the overlay (<= 256 characters)

The server answers a sample that was superseded before the engine read it with the newest
feedback again plus ``superseded: true`` (absent on processed feedback); before the engine sent
any feedback, that content is ``NOT_ANSWERED``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hal.quest.protocol import f32, matrix_to_pose7, pack, pose7_to_matrix

STATES = ("tracking", "infeasible", "awaiting_realign", "stale")
RECORDING_STATES = ("idle", "recording", "paused")
#: What a superseded sample's reply carries before the engine sent any feedback: not tracking,
#: no robot pose (q nil: draw nothing new), no IK solution, not recording.
NOT_ANSWERED: dict[str, Any] = {"state": "infeasible", "recording": "idle",
                                "text": "waiting for the console"}  # fmt: skip


def _name(value: Any) -> str | None:
    if value is None:
        return None
    return str(getattr(value, "value", value))


def _recording(value: Any) -> str:
    if isinstance(value, bool) or value is None:
        return "recording" if value else "idle"
    rec = _name(value)
    if rec not in RECORDING_STATES:
        valid = ", ".join(RECORDING_STATES)
        raise ValueError(f"feedback recording={value!r}; valid: bool or {valid}")
    return rec


def _q(value: Any) -> bytes | None:
    if value is None:
        return None
    q = np.asarray(value, dtype=np.float64).reshape(-1)
    if q.shape != (6,) or not np.all(np.isfinite(q)):
        raise ValueError(f"feedback q must be 6 finite joint angles [rad], got {q.tolist()!r}")
    return f32(q)


def _pose(value: Any, key: str) -> bytes:
    T = np.asarray(value, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"feedback {key} must be a finite 4x4 pose, got shape {T.shape}")
    return f32(matrix_to_pose7(T))


def feedback_message(
    seq: int, t: int, echo_seq: int, echo_t: int, feedback: dict[str, Any]
) -> dict[str, Any]:
    """The v1 ``feedback`` map for a feedback dict; raises ValueError naming a bad key."""
    unknown = set(feedback) - {"q", "state", "reason", "solution_index", "n_solutions",
                               "recording", "T_track_base", "held_T_world_tcp", "gripper",
                               "text"}  # fmt: skip
    if unknown:
        raise ValueError(f"feedback: unknown key(s) {', '.join(sorted(unknown))}")
    state = _name(feedback.get("state", "tracking"))
    if state not in STATES:
        raise ValueError(f"feedback state={state!r}; valid: {', '.join(STATES)}")
    n = int(feedback.get("n_solutions", 0))
    index = feedback.get("solution_index")
    msg: dict[str, Any] = {
        "type": "feedback", "seq": seq, "t": t, "echo_seq": echo_seq, "echo_t": echo_t,
        "q": _q(feedback.get("q")), "state": state, "reason": _name(feedback.get("reason")),
        "solution": 0 if index is None or n <= 0 else int(index) + 1, "n_solutions": n,
        "recording": _recording(feedback.get("recording")),
    }  # fmt: skip
    if not 0 <= msg["solution"] <= max(n, 0) or n < 0:
        raise ValueError(f"feedback solution_index={index} out of range for n_solutions={n}")
    for key, field in (("T_track_base", "base"), ("held_T_world_tcp", "held")):
        if feedback.get(key) is not None:
            msg[field] = _pose(feedback[key], key)
    gripper = feedback.get("gripper")
    if gripper is not None:
        g = float(gripper)
        if not (math.isfinite(g) and 0.0 <= g <= 1.0):
            raise ValueError(f"feedback gripper={gripper!r} must be in [0, 1]")
        msg["gripper"] = g
    if feedback.get("text") is not None:
        msg["text"] = str(feedback["text"])[:256]
    return msg


def not_answered_message() -> dict[str, Any]:
    """The ``feedback`` map (seq, t and echo fields 0) of ``NOT_ANSWERED``."""
    return feedback_message(0, 0, 0, 0, NOT_ANSWERED)


def encode_feedback(
    seq: int, t: int, echo_seq: int, echo_t: int, feedback: dict[str, Any]
) -> bytes:
    """One msgpack ``feedback`` frame."""
    return pack(feedback_message(seq, t, echo_seq, echo_t, feedback))


def feedback_dict(msg: dict[str, Any]) -> dict[str, Any]:
    """Inverse of ``feedback_message`` for a received frame (what a headset/operator sees).

    Adds ``echo_seq`` and ``echo_t_ns`` (the headset timestamp the feedback answers) and
    ``superseded`` (True: the server's reply to a sample the engine never processed).
    """
    q = msg.get("q")
    k = int(msg.get("solution", 0))

    def pose(name: str) -> Any:
        raw = msg.get(name)
        return None if raw is None else pose7_to_matrix(np.frombuffer(raw, "<f4"))

    return {
        "q": None if q is None else np.frombuffer(q, dtype="<f4").astype(np.float64),
        "state": msg.get("state"),
        "reason": msg.get("reason"),
        "solution_index": k - 1 if k > 0 else None,
        "n_solutions": int(msg.get("n_solutions", 0)),
        "recording": msg.get("recording"),
        "T_track_base": pose("base"),
        "held_T_world_tcp": pose("held"),
        "gripper": msg.get("gripper"),
        "text": msg.get("text"),
        "echo_seq": msg.get("echo_seq"),
        "echo_t_ns": msg.get("echo_t"),
        "superseded": msg.get("superseded") is True,
    }
