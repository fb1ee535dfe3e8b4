"""Protocol v1 decoder and encoders, without a network: round trips, rejections, frames, fuzz."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hal.quest import poses as p_poses
from hal.quest import protocol as p
from hal.quest.feedback import decode_feedback, encode_feedback
from hal.types import ControllerState, Feedback, FeedbackState, RecordingState


def rot_z(a: float) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    return T


def valid_sample(seq: int = 1, **overrides: object) -> dict[str, object]:
    T_head = rot_z(0.3)
    T_head[:3, 3] = (0.1, 0.2, 1.6)
    msg: dict[str, object] = {
        "type": "sample", "seq": seq, "t": 1_000_000 * seq,
        "head": p.f32(p_poses.matrix_to_pose7(T_head)),
        "wrist": p.f32([0.4, 0.0, 1.2, 0, 0, 0, 1]),
        "joints": p.f32(np.full(75, 0.5)),
        "confidence": 0.9,
        "controller": {"trigger": 0.2, "grip": 0.0, "x": False, "y": True,
                       "joystick": p.f32([0.1, -0.2])},
    }  # fmt: skip
    msg.update(overrides)
    return msg


def test_sample_round_trip() -> None:
    T_head = rot_z(0.7)
    T_head[:3, 3] = (0.3, -0.1, 1.7)
    joints = np.arange(75, dtype=np.float64).reshape(25, 3) / 100
    joints[4] = np.nan
    ctrl = ControllerState(trigger=0.5, grip=1.0, x=True, y=False, joystick=(0.25, -1.0))
    data = p.encode_sample(7, 123, T_head, T_head, joints, 0.8, ctrl, rtt_us=900)
    msg = p.decode(data)
    assert isinstance(msg, p.SampleMessage)
    assert (msg.seq, msg.t, msg.rtt_us) == (7, 123, 900)
    np.testing.assert_allclose(msg.T_head, T_head, atol=1e-6)
    assert msg.hand_joints is not None
    np.testing.assert_allclose(msg.hand_joints, joints, atol=1e-6)
    assert np.isnan(msg.hand_joints[4]).all()
    assert msg.controller == ControllerState(0.5, 1.0, True, False, (0.25, -1.0))


def test_hello_and_image_round_trip() -> None:
    hello = p.decode(p.encode_hello(0, 5, "tok", "image", "unity"))
    assert hello == p.Hello(0, 5, 1, "tok", "image", "unity")
    img = p.decode(p.encode_image(3, 9, b"\xff\xd8\xff\xe0rest", np.eye(4)))
    assert isinstance(img, p.ImageMessage) and img.jpeg.startswith(b"\xff\xd8")


def test_feedback_round_trip() -> None:
    base = rot_z(1.0)
    base[:3, 3] = (1.0, 0.5, 0.8)
    held = rot_z(-0.5)
    held[:3, 3] = (0.3, -0.1, 0.2)
    sent = Feedback(FeedbackState.INFEASIBLE, q=np.array([0.1, -1.2, 1.3, 0.0, 1.57, -3.0]),
                    reason="joint_limit", solution_index=2, n_solutions=8,
                    recording=RecordingState.PAUSED, T_track_base=base, held_T_track_tcp=held,
                    gripper=0.25, text="hold")  # fmt: skip
    msg = p.decode_server(encode_feedback(4, 10, 7, 123, sent))
    assert msg["solution"] == 3 and msg["echo_t"] == 123 and msg["echo_seq"] == 7
    got = decode_feedback(msg)
    assert sent.q is not None and got.q is not None
    np.testing.assert_allclose(got.q, sent.q, atol=1e-6)
    assert got.T_track_base is not None and got.held_T_track_tcp is not None
    np.testing.assert_allclose(got.T_track_base, base, atol=1e-6)
    np.testing.assert_allclose(got.held_T_track_tcp, held, atol=1e-6)
    assert (got.state, got.reason, got.solution_index, got.n_solutions, got.recording,
            got.gripper, got.text) == (FeedbackState.INFEASIBLE, "joint_limit", 2, 8,
                                       RecordingState.PAUSED, 0.25, "hold")  # fmt: skip


@pytest.mark.parametrize("state", list(FeedbackState))
def test_every_documented_state_decodes(state: FeedbackState) -> None:
    msg = p.decode_server(encode_feedback(1, 1, 1, 1, Feedback(state)))
    assert decode_feedback(msg) == Feedback(state)


@pytest.mark.parametrize(
    ("field", "value"),
    [("state", "flying"), ("recording", "maybe"), ("q", b"\x00" * 20), ("gripper", 2.0),
     ("n_solutions", -1)],
)  # fmt: skip
def test_bad_feedback_frame_raises_naming_the_field(field: str, value: object) -> None:
    msg = p.decode_server(encode_feedback(1, 1, 1, 1, Feedback()))
    with pytest.raises(ValueError, match=field):
        decode_feedback({**msg, field: value})


def test_webxr_mapping_is_the_documented_rotation() -> None:
    """webxr_to_track(p7) must equal C · T · Cᵀ; forward (-z) → +x, up (+y) → +z, right → -y."""
    rng = np.random.default_rng(0)
    C = np.eye(4)
    C[:3, :3] = p.C_TRACK_WEBXR
    assert np.linalg.det(p.C_TRACK_WEBXR) == pytest.approx(1.0)
    np.testing.assert_allclose(p.C_TRACK_WEBXR @ [0, 0, -1], [1, 0, 0])
    np.testing.assert_allclose(p.C_TRACK_WEBXR @ [0, 1, 0], [0, 0, 1])
    np.testing.assert_allclose(p.C_TRACK_WEBXR @ [1, 0, 0], [0, -1, 0])
    for _ in range(20):
        q = rng.normal(size=4)
        p7 = np.concatenate([rng.normal(size=3), q / np.linalg.norm(q)])
        expected = C @ p_poses.pose7_to_matrix(p7) @ C.T
        got = p_poses.pose7_to_matrix(p_poses.webxr_to_track(p7))
        np.testing.assert_allclose(got, expected, atol=1e-12)


def test_quaternion_matrix_round_trip_against_axis_angle() -> None:
    """matrix_to_quat ∘ quat_to_matrix is the identity (up to sign); checked vs Rodrigues."""
    rng = np.random.default_rng(2)
    for angle in [0.0, 1e-9, 0.5, math.pi - 1e-6, math.pi, *rng.uniform(0, math.pi, 30)]:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        R = np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K
        q = p_poses.matrix_to_quat(R)
        assert q[3] >= 0 and np.linalg.norm(q) == pytest.approx(1.0)
        np.testing.assert_allclose(p_poses.quat_to_matrix(q), R, atol=1e-9)


@pytest.mark.parametrize(
    ("data", "code"),
    [
        ("text", "bad_frame"),
        (b"\xc1", "bad_frame"),
        (msgpack.packb([1, 2]), "bad_frame"),
        (msgpack.packb({"seq": 1}), "bad_message"),
        (msgpack.packb({"type": "teleport", "seq": 1, "t": 1}), "unknown_type"),
        (p.pack(valid_sample(seq=-1)), "bad_message"),
        (p.pack(valid_sample(t=1.5)), "bad_message"),
        (p.pack(valid_sample(head=p.f32([0, 0, math.nan, 0, 0, 0, 1]))), "non_finite"),
        (p.pack(valid_sample(head=p.f32([0, 0, 0, 0, 0, 0, 2]))), "bad_message"),
        (p.pack(valid_sample(head=p.f32([0, 0, 0]))), "bad_message"),
        (p.pack(valid_sample(joints=p.f32(np.full(75, np.inf)))), "non_finite"),
        (p.pack(valid_sample(confidence=math.inf)), "non_finite"),
        (p.pack(valid_sample(confidence=1.5)), "bad_message"),
        (p.pack(valid_sample(controller={"trigger": "x"})), "bad_message"),
        (p.pack(valid_sample(controller={"joystick": p.f32([2.0, 0.0])})), "bad_message"),
        (p.pack({"type": "image", "seq": 1, "t": 1, "jpeg": b"PNG....."}), "bad_message"),
        (p.pack({"type": "hello", "seq": 0, "t": 0, "protocol": 1, "channel": "audio"}),
         "bad_message"),
        (b"\x00" * (p.MAX_MESSAGE_BYTES["pose"] + 1), "too_large"),
    ],
)  # fmt: skip
def test_decoder_rejects_with_code(data: bytes | str, code: str) -> None:
    with pytest.raises(p.ProtocolError) as info:
        p.decode(data, p.MAX_MESSAGE_BYTES["pose"])
    assert info.value.code == code
    assert info.value.code in p.ERROR_CODES


def test_decoder_keeps_seq_for_the_error_reply() -> None:
    with pytest.raises(p.ProtocolError) as info:
        p.decode(p.pack(valid_sample(seq=42, confidence=math.nan)))
    assert info.value.ref_seq == 42


# --- property-based fuzz --------------------------------------------------------------------------

KEYS = ["type", "seq", "t", "head", "wrist", "joints", "confidence", "controller", "jpeg",
        "protocol", "token", "channel", "rtt_us", "trigger", "joystick", "x"]  # fmt: skip
ints = st.integers(min_value=-(2**63), max_value=2**64 - 1)  # what msgpack can carry
scalars = st.one_of(
    st.none(), st.booleans(), ints, st.floats(), st.text(max_size=8), st.binary(max_size=32),
    st.sampled_from(["sample", "hello", "image", "pose", "error"]),
    st.sampled_from([bytes(28), bytes(8), bytes(300), p.f32([0, 0, 0, 0, 0, 0, 1]),
                     p.f32([math.nan] * 7), p.f32([math.inf] * 2), b"\xff\xd8\xff\xd9"]),
)  # fmt: skip
values = st.one_of(scalars, st.lists(scalars, max_size=3),
                   st.dictionaries(st.sampled_from(KEYS), scalars, max_size=4))  # fmt: skip
VALID = valid_sample(seq=3)
VALID_BYTES = p.pack(VALID)


@st.composite
def mutated_valid(draw: st.DrawFn) -> bytes:
    """A valid sample with one field replaced, then up to 3 bytes overwritten."""
    msg = dict(VALID)
    msg[draw(st.sampled_from(sorted(msg)))] = draw(values)
    data = bytearray(p.pack(msg))
    for _ in range(draw(st.integers(0, 3))):
        data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
    return bytes(data)


frames = st.one_of(
    st.binary(max_size=256),
    values.map(lambda v: msgpack.packb(v, use_bin_type=True)),
    st.dictionaries(st.sampled_from(KEYS), values, max_size=9).map(p.pack),
    mutated_valid(),
    st.text(max_size=8),
)


@settings(max_examples=10_000, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])  # fmt: skip
@given(frames)
def test_fuzz_decoder_only_raises_protocol_error(data: bytes | str) -> None:
    """≥10,000 generated frames: the decoder returns a valid message or raises ProtocolError."""
    try:
        msg = p.decode(data, p.MAX_MESSAGE_BYTES["pose"])
    except p.ProtocolError as err:
        assert err.code in p.ERROR_CODES
        return
    assert 0 <= msg.seq <= p.MAX_INT and 0 <= msg.t <= p.MAX_INT
    if isinstance(msg, p.SampleMessage):
        assert np.all(np.isfinite(msg.T_head))
        assert 0.0 <= msg.confidence <= 1.0
        assert msg.hand_joints is None or not np.any(np.isinf(msg.hand_joints))
