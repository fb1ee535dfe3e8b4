"""The WebXR page's egocentric images, in headless Chromium against the real headset link server.

Chromium's fake capture device (``--use-fake-device-for-media-stream``) plays the Quest's
passthrough camera: a 20 fps test pattern. With ``--use-fake-ui-for-media-stream`` the
camera permission is granted; without it headless Chromium denies it, as an operator would by
declining the headset-cameras prompt. IWER plays the headset (as in test_webxr_client.py); an
init script turns the emulated head with time, so an image's head pose shows whether it is the
pose at the image's exposure.

Missing prerequisites fail loudly (``pytest.fail``): this test must run in CI, never skip.
"""

from __future__ import annotations

import itertools
import math
import secrets
from collections.abc import Iterator
from typing import Any

import cv2
import numpy as np
import pytest
from playwright.sync_api import Browser, Page, Playwright, sync_playwright

from hal.quest.config import QuestConfig
from hal.quest.link import QuestHeadsetLink
from hal.quest.model_json import robot_model_json
from hal.quest.responder import Responder
from hal.types import EgocentricImage
from tests.test_webxr_client import (
    CHROMIUM_ARGS,
    F32_TOL,
    IWER_BOOT,
    chromium_path,
    open_xr_page,
    require_build,
    track_from_webxr,
    wait_until,
)

pytestmark = pytest.mark.browser

FAKE_CAMERA = ["--use-fake-device-for-media-stream"]
GRANT_CAMERA = ["--use-fake-ui-for-media-stream"]
FAKE_SIZE = (640, 480)  # what the page asks for; Chromium's fake device delivers it

HEAD_P = [0.2, 1.55, 0.1]
HEAD_YAW_AMPLITUDE = 0.5  # rad
HEAD_YAW_OMEGA = 1.5  # rad/s: up to 0.75 rad/s of head turn, 0.02 rad in 30 ms

#: The head turns with the page's clock: yaw(t) = A sin(w t), t = performance.now() [s].
HEAD_MOTION = f"""
;(() => {{
  const d = window.__iwer;
  const turn = () => {{
    const yaw = {HEAD_YAW_AMPLITUDE} * Math.sin({HEAD_YAW_OMEGA} * performance.now() / 1000);
    d.position.set({HEAD_P[0]}, {HEAD_P[1]}, {HEAD_P[2]});
    d.quaternion.set(0, Math.sin(yaw / 2), 0, Math.cos(yaw / 2));
    requestAnimationFrame(turn);
  }};
  requestAnimationFrame(turn);
}})();
"""

#: The truth, read by the test around the page's code: every XR frame's time [ms] and viewer
#: pose (WebXR, local-floor) once ``window.__truthSpace`` is set.
RECORD_XR_FRAMES = """
;(() => {
  const frames = (window.__xrFrames = []);
  const request = IWER.XRSession.prototype.requestAnimationFrame;
  IWER.XRSession.prototype.requestAnimationFrame = function (callback) {
    return request.call(this, (t, frame) => {
      const view = window.__truthSpace && frame.getViewerPose(window.__truthSpace);
      if (view && (!frames.length || frames[frames.length - 1].t !== t)) {
        const { position: p, orientation: q } = view.transform;
        frames.push({ t, p: [p.x, p.y, p.z], q: [q.x, q.y, q.z, q.w] });
        if (frames.length > 4000) frames.shift();
      }
      callback(t, frame);
    });
  };
})();
"""
START_RECORDING = """async () => {
  window.__truthSpace = await window.__iwer.activeSession.requestReferenceSpace('local-floor');
}"""

#: A browser without the camera API (MediaDevices), as on an old Quest Browser.
NO_MEDIA_DEVICES = """
;Object.defineProperty(Navigator.prototype, 'mediaDevices',
  { configurable: true, get: () => undefined });
"""


def rotation_error(A: np.ndarray, B: np.ndarray) -> float:
    """Angle [rad] of the rotation between two poses."""
    c = (np.trace(A[:3, :3].T @ B[:3, :3]) - 1) / 2
    return float(math.acos(max(-1.0, min(1.0, c))))


def nearest_frames(frames: list[dict[str, Any]], t_ns: int) -> list[tuple[float, np.ndarray]]:
    """The two XR frames nearest ``t_ns``: (distance [ms], T_head in track)."""
    by_dt = sorted(frames, key=lambda f: abs(f["t"] - t_ns / 1e6))[:2]
    return [(abs(f["t"] - t_ns / 1e6), track_from_webxr(f["p"], f["q"])) for f in by_dt]


@pytest.fixture(scope="module")
def playwright() -> Iterator[Playwright]:
    with sync_playwright() as pw:
        yield pw


def launch(pw: Playwright, extra: list[str]) -> Iterator[Browser]:
    b = pw.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS + extra)
    try:
        yield b
    finally:
        b.close()


@pytest.fixture(scope="module")
def camera_browser(playwright: Playwright) -> Iterator[Browser]:
    """Chromium with a fake camera and the permission granted."""
    yield from launch(playwright, FAKE_CAMERA + GRANT_CAMERA)


@pytest.fixture(scope="module")
def denying_browser(playwright: Playwright) -> Iterator[Browser]:
    """Chromium with a fake camera whose permission prompt is declined (headless default)."""
    yield from launch(playwright, FAKE_CAMERA)


@pytest.fixture
def link() -> Iterator[QuestHeadsetLink]:
    dist = require_build()
    config = QuestConfig(port=0, static_dir=str(dist), token=secrets.token_urlsafe(12))
    with QuestHeadsetLink(config, model=robot_model_json) as headset:
        yield headset


def open_page(browser: Browser, url: str, boot: str) -> tuple[Page, list[str]]:
    errors: list[str] = []
    return open_xr_page(browser, url, IWER_BOOT + boot, errors), errors


def collect(link: QuestHeadsetLink, n_images: int, timeout_s: float = 30.0
            ) -> list[EgocentricImage]:  # fmt: skip
    """Every new image (the newest, polled far faster than 10 Hz), until ``n_images`` arrived."""
    images: dict[int, EgocentricImage] = {}

    def step() -> int:
        img = link.read_image(1.0)
        if img is not None:
            images[img.seq] = img
        return len(images)

    wait_until(step, lambda n: n >= n_images, timeout_s, f"{n_images} images at the console")
    return [images[k] for k in sorted(images)]


def send_rate_hz(items: list[Any]) -> float:
    """Messages the page sent per second of its own clock: seq span over headset-time span."""
    first, last = items[0], items[-1]
    return (last.seq - first.seq) / ((last.headset_t_ns - first.headset_t_ns) / 1e9)


PAGE_COUNTERS = """() => ({ ...armimic.link, t: performance.now() })"""


def pose_link_figures(pages: list[tuple[Page, QuestHeadsetLink]], n_samples: int = 300
                      ) -> list[tuple[float, float, dict[str, int]]]:  # fmt: skip
    """Pages measured at the same time, each answered by a Responder on its own link, until each
    sent ``n_samples`` more samples. Per page: (send rate [Hz] on the page's clock, round-trip
    p50 [ms] it reported to its link over them, its link counters gained)."""
    responders = [Responder(link.server) for _, link in pages]
    for r in responders:
        r.start()
    try:
        before = [page.evaluate(PAGE_COUNTERS) for page, _ in pages]
        goal = [b["sent"] + n_samples for b in before]
        wait_until(lambda: [page.evaluate("armimic.link.sent") for page, _ in pages],
                   lambda sent: all(n >= g for n, g in zip(sent, goal, strict=True)), 60.0,
                   f"{n_samples} more samples from each page")  # fmt: skip
        after = [page.evaluate(PAGE_COUNTERS) for page, _ in pages]
        healths = [link.health() for _, link in pages]  # rtt: the last 256 reported
    finally:
        for r in responders:
            r.stop()
    figures = []
    for b, a, h in zip(before, after, healths, strict=True):
        gained = {k: a[k] - b[k] for k in ("sent", "dropped", "feedback", "superseded", "errors")}
        assert h.rtt_ms_p50 is not None, "a page reported no round trip"
        figures.append((gained["sent"] / ((a["t"] - b["t"]) / 1e3), h.rtt_ms_p50, gained))
    return figures


# --- tests ---------------------------------------------------------------------------------------


def test_images_arrive_with_the_head_pose_at_exposure_at_about_10_hz(
    camera_browser: Browser, link: QuestHeadsetLink
) -> None:
    page, errors = open_page(camera_browser, link.page_url, HEAD_MOTION + RECORD_XR_FRAMES)
    try:
        page.evaluate(START_RECORDING)
        page.wait_for_function("armimic.camera.status !== 'starting'", timeout=10_000)
        camera = page.evaluate("armimic.camera")
        assert camera["status"] == "on", camera
        assert (camera["width"], camera["height"]) == FAKE_SIZE
        page.wait_for_function("armimic.imageLink && armimic.imageLink.state === 'ready'",
                               timeout=10_000)  # fmt: skip
        assert any(line.startswith("camera: on") for line in page.evaluate("armimic.hud.lines"))
        images = collect(link, 30)
        camera = page.evaluate("armimic.camera")
        frames = page.evaluate("window.__xrFrames")
    finally:
        page.close()
    assert not errors, errors[:5]

    # Order and rate, on the headset's own clock: ~10 Hz, every image numbered and stamped later.
    seqs = [i.seq for i in images]
    assert seqs == sorted(seqs)
    assert all(b.headset_t_ns > a.headset_t_ns for a, b in itertools.pairwise(images))
    assert camera["timing"] == "captureTime"  # exposure from requestVideoFrameCallback
    rate = send_rate_hz(images)
    print(
        f"images {rate:.1f} Hz, {np.mean([len(i.jpeg) for i in images]) / 1024:.0f} KiB JPEG, "
        f"pose {camera['lastPoseDtMs']:.1f} ms from exposure (last); skipped {camera['skipped']}"
    )
    assert rate <= 11.0, f"{rate:.1f} Hz of images; camera {camera}"  # never faster
    # ~10 Hz on an idle machine; on a busy one the page skips the frames it cannot encode or
    # pair with a pose in time, and counts them (a page slower with nothing skipped is broken)
    skipped = camera["skipped"]["busy"] + camera["skipped"]["noPose"]
    assert rate >= 8.0 or skipped > 0, f"{rate:.1f} Hz of images, none skipped; camera {camera}"
    # Every image sent up to the last one seen was accepted (the hello is seq 1), none rejected;
    # the test sees only the newest at each poll (latest wins), so not all of them.
    assert link.health().images >= images[-1].seq - 1 and link.health().rejected == 0

    # Each image carries the head pose of the XR frame nearest its exposure (the head turns:
    # the pose of any later frame, e.g. when the JPEG was ready, is another pose).
    assert frames and frames[0]["t"] * 1e6 < images[0].headset_t_ns
    misses = []
    for img in images:
        assert img.T_head is not None and np.all(np.isfinite(img.T_head))
        (dt, nearest), (dt2, second) = nearest_frames(frames, img.headset_t_ns)
        assert dt <= 50.0  # the page sends none without an XR frame this close
        ok = np.allclose(img.T_head, nearest, atol=F32_TOL) or (
            dt2 - dt < 1.0 and np.allclose(img.T_head, second, atol=F32_TOL)
        )  # a tie
        if not ok:
            misses.append((img.seq, round(dt, 1), rotation_error(img.T_head, nearest)))
        # The browser exposes no intrinsics and no lens pose: the page sends none.
        assert img.intrinsics is None and img.T_head_cam is None
    assert not misses, f"images not stamped with the pose at exposure: {misses}"
    yaws = [math.atan2(i.T_head[1, 0], i.T_head[0, 0]) for i in images if i.T_head is not None]
    assert max(yaws) - min(yaws) > 0.3  # the head really turned while the images were taken

    # Real JPEGs of the camera's picture (Chromium's test pattern: not one flat colour).
    decoded = cv2.imdecode(np.frombuffer(images[-1].jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert decoded is not None and decoded.shape == (FAKE_SIZE[1], FAKE_SIZE[0], 3)
    assert float(decoded.std()) > 5.0


def test_pose_samples_keep_their_rate_and_round_trip_while_images_flow(
    camera_browser: Browser, link: QuestHeadsetLink
) -> None:
    """Two pages side by side in one browser, measured at the same time (so under the same CPU
    load): one streaming images, one with its camera off (&camera=off), each on its own link.
    Images are encoded off the render loop, so the streaming page sends samples at the rate of
    the other and its round trips stay where the other's are; every sample is answered."""
    other = QuestHeadsetLink(QuestConfig(port=0, token=link.token))
    with other:
        on, on_errors = open_page(camera_browser, link.page_url, "")
        off, off_errors = open_page(camera_browser, f"{link.page_url}&camera=off&ws={other.url}",
                                    "")  # fmt: skip
        try:
            on.wait_for_function("armimic.camera.sent >= 3", timeout=15_000)
            assert off.evaluate("armimic.camera.reason") == (
                "turned off in the page URL (camera=off)")  # fmt: skip
            assert off.evaluate("armimic.imageLink") is None
            images_before = on.evaluate("armimic.camera.sent")
            (rate_on, rtt_on, gained_on), (rate_off, rtt_off, gained_off) = pose_link_figures(
                [(on, link), (off, other)]
            )
            images = on.evaluate("armimic.camera.sent") - images_before
            assert off.evaluate("armimic.camera.sent") == 0
        finally:
            on.close()
            off.close()
        print(
            f"samples {rate_off:.1f} Hz / rtt p50 {rtt_off:.1f} ms without images; "
            f"{rate_on:.1f} Hz / {rtt_on:.1f} ms with {images} images meanwhile"
        )
        assert not on_errors and not off_errors, (on_errors + off_errors)[:5]
        assert images >= 10
        assert rate_on >= 0.8 * rate_off, (rate_on, rate_off)
        assert rtt_on <= 2 * rtt_off + 20.0, (rtt_on, rtt_off)
        # Nothing dropped at the page, and every sample the console accepted was answered,
        # processed or superseded (but the newest, perhaps unread).
        for gained, headset in ((gained_on, link), (gained_off, other)):
            assert gained["errors"] == 0 and gained["dropped"] == 0, gained
            health = headset.health()
            assert health.rejected == 0 and health.feedback_dropped == 0, health
            assert health.samples - health.feedback_sent - health.superseded <= 1, health


@pytest.mark.parametrize(
    ("boot", "reason"),
    [
        ("", "permission denied"),
        (NO_MEDIA_DEVICES, "this browser has no camera API (MediaDevices.getUserMedia)"),
    ],
    ids=["permission-denied", "no-camera-api"],
)
def test_no_camera_shows_on_the_hud_and_in_link_health(
    denying_browser: Browser, link: QuestHeadsetLink, boot: str, reason: str
) -> None:
    page, errors = open_page(denying_browser, link.page_url, boot)
    try:
        page.wait_for_function("armimic.camera.status === 'off'", timeout=10_000)
        assert page.evaluate("armimic.camera.reason") == reason
        assert f"no headset camera: {reason}" in page.evaluate("armimic.hud.lines")
        assert page.evaluate("document.getElementById('camera-text').textContent") == (
            f"no headset camera: {reason}")  # fmt: skip
        health = wait_until(link.health, lambda h: h.camera == reason, 10.0,
                            "the page's camera status at the console")  # fmt: skip
        assert health.images_off == f"no egocentric images ({reason})"
        assert f"no egocentric images ({reason})" in health.line()
        assert health.image_connections == 0 and health.images == 0
        assert health.rate_hz > 0  # the pose channel is unaffected
        assert page.evaluate("armimic.imageLink") is None
    finally:
        page.close()
    assert not errors, errors[:5]
