"""Cameras by name (issue 16): HAL config, the UVC backend on a video file, two RealSense
playback cameras recorded into one episode and processed into a two-view dataset, and the
policy-view -> camera mapping of deployment."""

from __future__ import annotations

import dataclasses
import itertools
import json
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from test_sessions_helpers import PERIOD, T0, make_sample

from hal.config import PRIMARY_CAMERA, load_hal_config
from hal.errors import ConfigError, DeviceConnectionError, DeviceTimeoutError
from hal.factory import build_devices
from hal.mock.camera import MockCamera
from hal.quest.camera import HeadsetCamera
from hal.realsense import RealSenseCamera, write_recording
from hal.types import CameraIntrinsics, ColorFrame
from hal.uvc.camera import UvcCamera
from hal.uvc.config import UvcConfig
from learning.dataset import ChunkDataset, DatasetError
from learning.deploy.sources import HEADSET, ViewMappingError, resolve_views
from learning.processing.build import build_dataset
from sessions.align import read_aligned
from sessions.capture import EpisodeCapture
from sessions.episode import Calibration
from sessions.recorder import RecorderConfig
from sessions.store import EpisodeStore

H, W = 48, 64
K = CameraIntrinsics(W, H, 60.0, 60.0, 32.0, 24.0)


def _toml(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "hal.toml"
    p.write_text(text)
    return p


# ---- config -------------------------------------------------------------------------------


def test_old_single_camera_config_is_the_primary_camera(tmp_path: Path) -> None:
    d = build_devices(load_hal_config(_toml(tmp_path, '[hal.camera]\ntype = "mock"\n')))
    assert list(d.cameras) == [PRIMARY_CAMERA] and d.cameras[PRIMARY_CAMERA] is d.camera


def test_named_cameras_are_built_by_type(tmp_path: Path) -> None:
    cfg = load_hal_config(_toml(tmp_path, """
[hal.cameras.head_cam]
type = "mock"
mount = "head_fixed"
[hal.cameras.quest]
type = "headset"
[hal.cameras.webcam]
type = "uvc"
source = "/dev/video9"
[hal.views]
ego = "head_cam"
"""))
    d = build_devices(cfg)
    assert list(d.cameras) == [PRIMARY_CAMERA, "head_cam", "quest", "webcam"]
    head = d.cameras["head_cam"]
    assert isinstance(head, MockCamera) and head.config.mount == "head_fixed"
    assert isinstance(d.cameras["quest"], HeadsetCamera) and d.cameras["quest"].link is d.headset
    assert isinstance(d.cameras["webcam"], UvcCamera) and cfg.views == {"ego": "head_cam"}
    # the head-fixed camera is not the external one, and is near the operator's eye
    assert not np.allclose(head.T_world_cam, d.camera.T_world_cam)  # type: ignore[union-attr]
    assert head.T_world_cam[2, 3] > 0.7


@pytest.mark.parametrize("text, names", [
    ('[hal.cameras.top]\ntype = "kinect"\n', r"\[hal.cameras.top\].type: unknown camera backend "
                                             r"'kinect'.*headset, mock, realsense, uvc"),
    ('[hal.camera]\ntype = "mock"\n[hal.cameras.camera]\ntype = "mock"\n',
     r"\[hal.cameras.camera\]: duplicate camera name 'camera'"),
    ('[hal.cameras.ego]\ntype = "mock"\n', r"\[hal.cameras.ego\]: 'ego' is the recordings' view"),
    ('[hal.cameras.top]\ntype = "mock"\n[hal.views]\nego = "head_cam"\n',
     r"\[hal.views\].ego: camera 'head_cam' is not configured; cameras: camera, top"),
    ('[hal.cameras.top]\ntype = "mock"\nmount = "ceiling"\n', r"mount.*'ceiling'.*head_fixed"),
    ('[hal.cameras.top]\ntype = "uvc"\nfx = 500.0\n', r"give all of fx, fy, cx, cy"),
])  # fmt: skip
def test_config_errors_name_the_camera(tmp_path: Path, text: str, names: str) -> None:
    with pytest.raises(ConfigError, match=names):
        load_hal_config(_toml(tmp_path, text))


def test_primary_camera_must_give_depth(tmp_path: Path) -> None:
    cfg = load_hal_config(_toml(tmp_path, '[hal.camera]\ntype = "uvc"\n'))
    with pytest.raises(ConfigError, match=r"\[hal.camera\]: type 'uvc' gives no depth"):
        build_devices(cfg)


# ---- UVC backend on a video file -----------------------------------------------------------

N_VIDEO = 12


def _video(path: Path, fps: float = 40.0) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), fps, (W, H))
    assert writer.isOpened(), "OpenCV cannot write MJPG here"
    for i in range(N_VIDEO):
        writer.write(np.full((H, W, 3), (20 * i, 10, 200 - 10 * i), np.uint8))  # BGR
    writer.release()
    return path


def test_uvc_reads_a_video_file_stamped_on_arrival(tmp_path: Path) -> None:
    path = _video(tmp_path / "clip.avi")
    cam = UvcCamera(UvcConfig(source=str(path), loop=False, width=W, height=H, fx=60.0,
                              fy=60.0, cx=32.0, cy=24.0))  # fmt: skip
    seen: dict[int, ColorFrame] = {}
    start = time.monotonic_ns()
    with cam, pytest.raises(DeviceTimeoutError, match="video file has ended"):
        while True:
            f = cam.read_latest(0.5)
            assert start <= f.t_ns <= time.monotonic_ns()  # stamped when it arrived
            seen[f.frame_number] = f
            time.sleep(0.005)
    frames = [seen[n] for n in sorted(seen)]
    assert len(frames) >= N_VIDEO // 2 and max(seen) == N_VIDEO
    assert all(a.t_ns < b.t_ns for a, b in itertools.pairwise(frames))
    for f in frames:  # RGB of the BGR written: red falls with the frame index, blue rises
        i = f.frame_number - 1
        np.testing.assert_allclose(f.color.reshape(-1, 3).mean(0), (200 - 10 * i, 10, 20 * i),
                                   atol=6)  # fmt: skip
        assert f.intrinsics == K and f.color.shape == (H, W, 3)


def test_uvc_video_file_loops_and_old_frames_time_out(tmp_path: Path) -> None:
    path = _video(tmp_path / "clip.avi", fps=200.0)
    with UvcCamera(UvcConfig(source=str(path), loop=True)) as cam:
        numbers: set[int] = set()
        deadline = time.monotonic() + 5.0
        while len(numbers) < N_VIDEO + 3 and time.monotonic() < deadline:
            numbers.add(cam.read_latest(0.5).frame_number)
        assert max(numbers) > N_VIDEO  # it went on after the file's last frame
        assert cam.read_latest(0.5).intrinsics is None  # none configured


def test_uvc_errors_are_typed_and_name_the_source(tmp_path: Path) -> None:
    with pytest.raises(DeviceConnectionError, match="no such device or video file"):
        UvcCamera(UvcConfig(source=str(tmp_path / "absent.avi"))).connect()
    path = _video(tmp_path / "clip.avi")
    cam = UvcCamera(UvcConfig(source=str(path), width=320, height=240, fx=1.0, fy=1.0, cx=1.0,
                              cy=1.0))  # fmt: skip
    with cam, pytest.raises(DeviceConnectionError, match=r"frames are 64x48 .* for 320x240"):
        cam.read_latest(1.0)


# ---- two RealSense playback cameras -> one episode -> a two-view dataset -------------------


def _rs_recording(path: Path, rgb: tuple[int, int, int]) -> Path:
    noise = np.random.default_rng(0).integers(0, 8, (8, H, W, 3))
    color = np.clip(np.asarray(rgb)[None, None, None] + noise, 0, 255).astype(np.uint8)
    depth = np.full((8, H, W), 900, np.uint16)
    return write_recording(path, color, depth, K, depth_scale=0.001, fps=30, serial=path.stem)


@pytest.mark.realsense
def test_two_realsense_cameras_record_into_one_episode_and_a_two_view_dataset(
    tmp_path: Path,
) -> None:
    a = _rs_recording(tmp_path / "ext.db3", (200, 30, 30))
    b = _rs_recording(tmp_path / "top.db3", (30, 30, 200))
    cfg = load_hal_config(_toml(tmp_path, f"""
[hal.camera]
type = "realsense"
playback_file = "{a}"
[hal.cameras.top]
type = "realsense"
playback_file = "{b}"
"""))
    d = build_devices(cfg)
    ext, top = d.camera, d.cameras["top"]
    assert isinstance(ext, RealSenseCamera) and isinstance(top, RealSenseCamera)
    # both look straight up (optical z along world z), away from the arm: nothing is masked
    T_world_top, T_world_ext = np.eye(4), np.eye(4)
    T_world_top[:3, 3], T_world_ext[:3, 3] = (0.0, -0.5, 0.8), (0.0, 0.5, 0.8)
    n = 12
    with EpisodeStore(tmp_path / "data") as store:
        cap = EpisodeCapture.open(
            store, task="pickplace", modality="robot", t0_ns=T0,
            calibration=Calibration(T_world_cam=T_world_ext, intrinsics=K),
            config=RecorderConfig(block_when_full=True, fsync=False),
            camera_poses={"top": T_world_top},
        )  # fmt: skip
        with ext, top:
            for i in range(n):
                t = T0 + i * PERIOD
                fa, fb = ext.read_latest(1.0), top.read_latest(1.0)
                assert fa.serial == "ext" and fb.serial == "top"
                sample = make_sample(t)  # stamped on the grid: the playback's clock is the host's
                cap.submit(dataclasses.replace(sample, ext=dataclasses.replace(fa, t_ns=t),
                                               cameras={"top": dataclasses.replace(fb, t_ns=t)}))
        rec = cap.stop(T0 + n * PERIOD)
        ep = read_aligned(store.file_path(rec))
        assert ep.views == ["ext", "ego", "top"]
        cam = ep.cameras["top"]
        assert cam.color.shape == (n, H, W, 3) and cam.depth is not None
        assert cam.intrinsics == K and cam.depth_scale == pytest.approx(0.001)
        assert cam.T_world_cam is not None and np.abs(cam.T_world_cam - T_world_top).max() < 1e-9
        assert (cam.depth == 900).all()
        assert ep.ext_color is not None and ep.ext_color[..., 0].mean() > 150  # red scene
        assert cam.color[..., 2].mean() > 150  # blue scene
        out = tmp_path / "ds"
        summary = build_dataset(store, [rec], out, (24, 32), workers=1, views=["ext", "top"])
        assert summary["views"] == ["ext", "top"]
        with pytest.raises(DatasetError, match=r"missing image stream\(s\) \['side'\]"):
            build_dataset(store, [rec], tmp_path / "ds2", (24, 32), workers=1,
                          views=["ext", "side"])  # fmt: skip
        default = build_dataset(store, [rec], tmp_path / "ds3", (24, 32), workers=1)
        assert default["views"] == ["ego", "ext", "top"]  # every stream the episodes share
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["views"] == ["ext", "top"]
    assert set(manifest["episodes"][0]["view_poses"]) == {"ext", "top"}
    data = ChunkDataset(out, chunk_size=4, image_hw=(24, 32))
    item = data[0]
    assert item["images"].shape == (2, 3, 24, 32)
    red, blue = item["images"][0].mean((1, 2)), item["images"][1].mean((1, 2))
    assert red[0] > red[2] and blue[2] > blue[0]  # view order as asked: ext, then top
    np.testing.assert_allclose(data.view_poses["top"], T_world_top, atol=1e-6)  # base = world
    # each view's intrinsics, as fractions of its image size (view rotation warps with them)
    want = [K.fx / K.width, K.fy / K.height, K.cx / K.width, K.cy / K.height]
    np.testing.assert_allclose(item["intrinsics"].numpy(), [want, want], rtol=1e-6)


# ---- deployment's view mapping -------------------------------------------------------------


def test_views_map_to_cameras_and_a_missing_one_is_named() -> None:
    cams = {PRIMARY_CAMERA: object(), "head_cam": object()}
    assert resolve_views(("ego", "ext"), cams) == {"ego": HEADSET, "ext": PRIMARY_CAMERA}  # type: ignore[arg-type]
    assert resolve_views(("ego", "ext"), cams, {"ego": "head_cam"}) == {  # type: ignore[arg-type]
        "ego": "head_cam", "ext": PRIMARY_CAMERA}
    assert resolve_views(("head_cam",), cams) == {"head_cam": "head_cam"}  # type: ignore[arg-type]
    assert resolve_views(("ext",), cams, requested={"ext": "head_cam"}) == {  # type: ignore[arg-type]
        "ext": "head_cam"}
    with pytest.raises(ViewMappingError, match=r"view 'ego' maps to no camera: give --view ego="):
        resolve_views(("ego", "ext"), cams, headset=False)  # type: ignore[arg-type]
    with pytest.raises(ViewMappingError, match=r"--view ego=nope: no camera 'nope'"):
        resolve_views(("ego",), cams, requested={"ego": "nope"})  # type: ignore[arg-type]
    with pytest.raises(ViewMappingError, match=r"--view side=camera: the policy has no view"):
        resolve_views(("ext",), cams, requested={"side": PRIMARY_CAMERA})  # type: ignore[arg-type]
