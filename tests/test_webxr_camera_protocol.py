"""The image message's optional camera fields and the sample's camera status (protocol v1), and
how link health reports a connected headset that sends no egocentric images."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from hal.quest import protocol as p
from hal.quest.config import QuestConfig
from hal.quest.health import HealthTracker
from hal.quest.server import HeadsetServer
from hal.types import CameraIntrinsics, ControllerState
from tests.polling import wait_until
from tests.test_quest_protocol import rot_z, valid_sample
from tests.test_quest_server import TOKEN, paired, recv

JPEG = b"\xff\xd8\xff\xe0jpegdata\xff\xd9"
INTRINSICS = CameraIntrinsics(1280, 960, 870.5, 871.25, 641.0, 479.5, (0.1, -0.02, 0.0, 0.0, 0.001))


def cam_in_head() -> np.ndarray:
    """A camera 8 cm ahead of and 3 cm left of the head's origin, looking forward: optical
    z = head x, optical x (right) = head -y, optical y (down) = head -z."""
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
    T[:3, 3] = (0.08, 0.03, -0.01)
    return T


def image_msg(**fields: Any) -> dict[str, Any]:
    msg: dict[str, Any] = {"type": "image", "seq": 3, "t": 9, "jpeg": JPEG}
    msg.update(fields)
    return msg


def intrinsics_map(**overrides: Any) -> dict[str, Any]:
    m: dict[str, Any] = {"width": 1280, "height": 960, "fx": 870.5, "fy": 871.25, "cx": 641.0,
                         "cy": 479.5, "coeffs": p.f32([0.1, -0.02, 0.0, 0.0, 0.001])}  # fmt: skip
    m.update(overrides)
    return {k: v for k, v in m.items() if v is not None}


# --- decode --------------------------------------------------------------------------------------


def test_image_round_trip_with_intrinsics_and_camera_pose() -> None:
    T_head = rot_z(0.4)
    T_head[:3, 3] = (0.2, -0.1, 1.6)
    msg = p.decode(p.encode_image(3, 9, JPEG, T_head, INTRINSICS, cam_in_head()))
    assert isinstance(msg, p.ImageMessage)
    assert msg.intrinsics is not None and msg.T_head_cam is not None and msg.T_head is not None
    k = msg.intrinsics
    assert (k.width, k.height) == (1280, 960)
    assert (k.fx, k.fy, k.cx, k.cy) == pytest.approx((870.5, 871.25, 641.0, 479.5))
    assert k.coeffs == pytest.approx(INTRINSICS.coeffs, abs=1e-7)
    np.testing.assert_allclose(msg.T_head_cam, cam_in_head(), atol=1e-6)
    np.testing.assert_allclose(msg.T_head, T_head, atol=1e-6)


def test_image_without_the_optional_fields_is_still_v1() -> None:
    """What the WebXR page sends (the browser exposes no intrinsics or lens pose)."""
    msg = p.decode(p.pack(image_msg(head=p.f32([0, 0, 1.6, 0, 0, 0, 1]))))
    assert isinstance(msg, p.ImageMessage)
    assert msg.intrinsics is None and msg.T_head_cam is None and msg.T_head is not None
    no_coeffs = p.decode(p.pack(image_msg(intrinsics=intrinsics_map(coeffs=None))))
    assert isinstance(no_coeffs, p.ImageMessage) and no_coeffs.intrinsics is not None
    assert no_coeffs.intrinsics.coeffs == (0.0, 0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("intrinsics", "code", "names"),
    [
        ("pinhole", "bad_message", "intrinsics must be a map"),
        (intrinsics_map(fx=None), "bad_message", "'intrinsics.fx'"),
        (intrinsics_map(width=1280.0), "bad_message", "intrinsics.width must be an int"),
        (intrinsics_map(height=0), "bad_message", "intrinsics.height=0"),
        (intrinsics_map(fx=0.0), "bad_message", "intrinsics.fx=0"),
        (intrinsics_map(fy=-5.0), "bad_message", "intrinsics.fy=-5"),
        (intrinsics_map(fy=math.nan), "non_finite", "intrinsics.fy is not finite"),
        (intrinsics_map(cx=1500.0), "bad_message", "intrinsics.cx=1500"),
        (intrinsics_map(cy="middle"), "bad_message", "intrinsics.cy must be a number"),
        (intrinsics_map(coeffs=b"\x00\x00"), "bad_message", "intrinsics.coeffs"),
        (intrinsics_map(coeffs=[0.1, 0.0]), "bad_message", "intrinsics.coeffs"),
        (intrinsics_map(coeffs=p.f32([0.1, math.inf])), "non_finite", "intrinsics.coeffs"),
    ],
)
def test_bad_intrinsics_name_the_field(intrinsics: Any, code: str, names: str) -> None:
    with pytest.raises(p.ProtocolError) as err:
        p.decode(p.pack(image_msg(intrinsics=intrinsics)))
    assert err.value.code == code and names in err.value.message, err.value.message
    assert err.value.ref_seq == 3


@pytest.mark.parametrize(
    ("pose", "code", "names"),
    [
        (p.f32([0, 0, 0, 0, 0, 0, 2]), "bad_message", "cam_in_head quaternion"),
        (p.f32([0, 0, math.nan, 0, 0, 0, 1]), "non_finite", "cam_in_head pose"),
        (p.f32([0, 0, 0]), "bad_message", "cam_in_head has 12 bytes"),
    ],
)
def test_bad_camera_pose_names_the_field(pose: bytes, code: str, names: str) -> None:
    with pytest.raises(p.ProtocolError) as err:
        p.decode(p.pack(image_msg(cam_in_head=pose)))
    assert err.value.code == code and names in err.value.message, err.value.message


def test_sample_camera_status_round_trip_and_validation() -> None:
    data = p.encode_sample(1, 2, np.eye(4), None, None, 0.0, ControllerState(),
                           camera="permission denied")  # fmt: skip
    msg = p.decode(data)
    assert isinstance(msg, p.SampleMessage) and msg.camera == "permission denied"
    legacy = p.decode(p.pack(valid_sample()))
    assert isinstance(legacy, p.SampleMessage) and legacy.camera is None
    for bad, names in ((7, "camera must be a string"), ("x" * 300, "camera longer than")):
        with pytest.raises(p.ProtocolError) as err:
            p.decode(p.pack(valid_sample(camera=bad)))
        assert names in err.value.message


# --- link health ---------------------------------------------------------------------------------


def test_health_says_why_a_connected_headset_sends_no_images() -> None:
    tracker = HealthTracker(stale_ns=150_000_000)
    assert tracker.snapshot(0, 0, None).images_off is None  # no headset: nothing to say
    h = tracker.snapshot(1, 0, None)
    assert h.images_off == ("no egocentric images (the headset sends none and reports no camera "
                            "status)")  # fmt: skip
    tracker.camera = "permission denied"
    h = tracker.snapshot(1, 0, None)
    assert h.camera == "permission denied"
    assert h.images_off == "no egocentric images (permission denied)"
    assert h.line().endswith("| no egocentric images (permission denied)")
    tracker.camera = p.CAMERA_ON
    assert "camera is on, but none arrived" in str(tracker.snapshot(1, 1, None).images_off)
    tracker.on_image(time.monotonic_ns())
    h = tracker.snapshot(1, 1, None)
    assert h.images_off is None and "no egocentric" not in h.line()


@pytest.fixture
def server() -> Iterator[HeadsetServer]:
    srv = HeadsetServer(QuestConfig(port=0, token=TOKEN), model=lambda: {"dh": 1})
    srv.start()
    yield srv
    srv.stop()


def test_server_keeps_intrinsics_camera_pose_and_the_camera_status(server: HeadsetServer) -> None:
    with paired(server) as pose, paired(server, "image") as image:
        pose.send(p.pack(valid_sample(seq=1, camera="no camera found")))
        assert wait_until(lambda: server.health().camera == "no camera found")
        assert server.health().images_off == "no egocentric images (no camera found)"
        image.send(p.encode_image(1, 5, JPEG, np.eye(4), INTRINSICS, cam_in_head()))
        assert wait_until(lambda: server.read_image(5.0) is not None)
        got = server.read_image(5.0)
        assert got is not None and got.intrinsics is not None and got.T_head_cam is not None
        assert got.intrinsics.width == 1280 and got.intrinsics.fx == pytest.approx(870.5)
        np.testing.assert_allclose(got.T_head_cam, cam_in_head(), atol=1e-6)
        assert server.health().images_off is None  # an image arrived in the last second
        image.send(p.pack(image_msg(seq=2, intrinsics=intrinsics_map(fx=0.0))))
        err = recv(image)
        assert err["code"] == "bad_message" and "intrinsics.fx" in err["message"]
    assert server.health().rejected_by_code == {"bad_message": 1}
