"""Feedback (console → headset): ``hal.types.Feedback`` and its protocol-v1 ``feedback`` map.

Wire fields (docs/protocol.md "feedback"): ``q`` (6 little-endian float32 [rad] or nil),
``state``, ``reason``, ``solution`` (k = solution_index + 1, 0: none) of ``n_solutions``,
``recording``, ``base`` (T_track_base) and ``held`` (the held TCP pose, ``held_T_track_tcp``) as
pose7 float32 in the headset's ``track`` frame [m], ``gripper`` in [0, 1], ``text``
(<= 256 characters).

The server answers a sample that was superseded before the engine read it with the newest
feedback again plus ``superseded: true`` (absent on processed feedback); before the engine sent
any feedback, that content is ``NOT_ANSWERED``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hal.quest.protocol import f32, matrix_to_pose7, pack, pose7_to_matrix
from hal.types import Feedback, FeedbackState, FloatArray, RecordingState

#: What a superseded sample's reply carries before the engine sent any feedback: not tracking,
#: no robot pose (q nil: draw nothing new), no IK solution, not recording.
NOT_ANSWERED = Feedback(state=FeedbackState.INFEASIBLE, recording=RecordingState.IDLE,
                        text="waiting for the console")  # fmt: skip


def feedback_message(seq: int, t: int, echo_seq: int, echo_t: int, fb: Feedback) -> dict[str, Any]:
    """The v1 ``feedback`` map of ``fb`` (already validated by ``Feedback`` itself)."""
    k = 0 if fb.solution_index is None else fb.solution_index + 1
    msg: dict[str, Any] = {
        "type": "feedback", "seq": seq, "t": t, "echo_seq": echo_seq, "echo_t": echo_t,
        "q": None if fb.q is None else f32(fb.q), "state": fb.state.value, "reason": fb.reason,
        "solution": k, "n_solutions": fb.n_solutions, "recording": fb.recording.value,
    }  # fmt: skip
    for T, field in ((fb.T_track_base, "base"), (fb.held_T_track_tcp, "held")):
        if T is not None:
            msg[field] = f32(matrix_to_pose7(T))
    if fb.gripper is not None:
        msg["gripper"] = float(fb.gripper)
    if fb.text is not None:
        msg["text"] = fb.text[:256]
    return msg


def not_answered_message() -> dict[str, Any]:
    """The ``feedback`` map (seq, t and echo fields 0) of ``NOT_ANSWERED``."""
    return feedback_message(0, 0, 0, 0, NOT_ANSWERED)


def encode_feedback(seq: int, t: int, echo_seq: int, echo_t: int, fb: Feedback) -> bytes:
    """One msgpack ``feedback`` frame."""
    return pack(feedback_message(seq, t, echo_seq, echo_t, fb))


def _pose(msg: dict[str, Any], field: str) -> FloatArray | None:
    raw = msg.get(field)
    return None if raw is None else pose7_to_matrix(np.frombuffer(raw, "<f4"))


def decode_feedback(msg: dict[str, Any]) -> Feedback:
    """Inverse of ``feedback_message`` for a received map (what a headset or operator sees);
    raises ValueError naming a bad field. The echo fields and ``superseded`` stay in ``msg``."""
    q = msg.get("q")
    k = int(msg.get("solution", 0))
    return Feedback(
        state=msg.get("state", FeedbackState.TRACKING),
        q=None if q is None else np.frombuffer(q, dtype="<f4").astype(np.float64),
        reason=msg.get("reason"), solution_index=k - 1 if k > 0 else None,
        n_solutions=int(msg.get("n_solutions", 0)), recording=msg.get("recording", "idle"),
        T_track_base=_pose(msg, "base"), held_T_track_tcp=_pose(msg, "held"),
        gripper=msg.get("gripper"), text=msg.get("text"),
    )  # fmt: skip
