"""The WebXR headset page (hal/quest/webxr) against the real headset link server, in Chromium.

The page under test is the real build (``hal/quest/webxr/dist``), served with ``/model.json`` by the
console's own ``QuestHeadsetLink`` on loopback. Meta's IWER WebXR emulator (``node_modules/iwer``,
a devDependency) is injected before the page's scripts only here, in test mode; it plays a Quest 3
with the right hand tracked and the left controller held at the same time. The test drives that
hand and controller and checks what the console receives, then sends feedback and checks what the
page draws (the page exposes its rendered state on ``window.armimic``).

Missing prerequisites fail loudly (``pytest.fail``): this test must run in CI, never skip.
Set ARMIMIC_UPDATE_DOCS=1 to rewrite docs/img/webxr-preview.png from the preview test.
"""

from __future__ import annotations

import itertools
import math
import os
import secrets
import shutil
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from playwright.sync_api import Browser, Page, sync_playwright

from core.kinematics import fk
from core.robot import DEFAULT_TCP, GRIPPER, LINK_CAPSULES, Q_HOME
from hal.factory import Devices
from hal.quest.config import QuestConfig
from hal.quest.link import QuestHeadsetLink
from hal.quest.model_json import robot_model_json
from hal.quest.protocol import C_TRACK_WEBXR
from hal.quest.responder import Responder
from hal.types import HAND_JOINT_NAMES, INDEX_TIP, THUMB_TIP, Feedback, HeadsetSample

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[1]
WEBXR = ROOT / "hal" / "quest" / "webxr"
DIST = WEBXR / "dist"
IWER_JS = WEBXR / "node_modules" / "iwer" / "build" / "iwer.min.js"
SCREENSHOT = ROOT / "docs" / "img" / "webxr-preview.png"
SETUP_HINT = "run `bash .ci/dev setup` (it runs npm ci && npm run build in hal/quest/webxr)"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
EE_OK = "#3fa7ff"
EE_INFEASIBLE = "#ff2020"
F32_TOL = 2e-5  # float32 on the wire

#: A Quest 3 with the right hand and the left controller at once (Quest's multimodal input /
#: tracked-sources): IWER lists either both controllers or both hands, so its active inputs are
#: replaced by that pair.
IWER_BOOT = """
;(() => {
  const device = new IWER.XRDevice(IWER.metaQuest3, { stereoEnabled: false });
  device.installRuntime({ forceInstall: true });
  Object.defineProperty(device, 'activeInputs', {
    configurable: true,
    get() {
      return [device.hands.right, device.controllers.left].filter((i) => i && i.connected);
    },
  });
  window.__iwer = device;
})();
"""

#: A Quest Browser that grants ``tracked-sources``: the hand is the session's input source, the
#: controller in use by the other hand is only in ``session.trackedSources``.
IWER_BOOT_TRACKED_SOURCES = """
;(() => {
  const config = { ...IWER.metaQuest3,
    supportedFeatures: [...IWER.metaQuest3.supportedFeatures, 'tracked-sources'] };
  const device = new IWER.XRDevice(config, { stereoEnabled: false });
  device.installRuntime({ forceInstall: true });
  Object.defineProperty(device, 'activeInputs', {
    configurable: true,
    get() {
      return [device.hands.right, device.controllers.left].filter((i) => i && i.connected);
    },
  });
  Object.defineProperty(device, 'inputSources', {
    configurable: true,
    get() { return [device.hands.right.inputSource]; },
  });
  Object.defineProperty(IWER.XRSession.prototype, 'trackedSources', {
    configurable: true,
    get() { return [device.controllers.left.inputSource]; },
  });
  window.__iwer = device;
})();
"""

#: A browser that offers neither passthrough (immersive-ar) nor hand tracking.
IWER_BOOT_DEGRADED = """
;(() => {
  const config = { ...IWER.metaQuest3, supportedSessionModes: ['inline', 'immersive-vr'],
    supportedFeatures: IWER.metaQuest3.supportedFeatures.filter((f) => f !== 'hand-tracking') };
  const device = new IWER.XRDevice(config, { stereoEnabled: false });
  device.installRuntime({ forceInstall: true });
  Object.defineProperty(device, 'activeInputs', {
    configurable: true,
    get() {
      return [device.hands.right, device.controllers.left].filter((i) => i && i.connected);
    },
  });
  window.__iwer = device;
})();
"""

# What the test reads from the page itself through the live XR session (independent of the
# page's code): every right-hand joint position and the viewer pose, in WebXR coordinates.
READ_XR_TRUTH = """
async () => {
  const session = window.__iwer.activeSession;
  const space = await session.requestReferenceSpace('local-floor');
  return await new Promise((resolve) => session.requestAnimationFrame((t, frame) => {
    const src = [...session.inputSources].find((s) => s.hand && s.handedness === 'right');
    const joints = [...src.hand.values()].map((j) => {
      const p = frame.getJointPose(j, space).transform.position;
      return [p.x, p.y, p.z];
    });
    const v = frame.getViewerPose(space).transform;
    resolve({ joints, names: [...src.hand.keys()],
              head: [v.position.x, v.position.y, v.position.z],
              headQ: [v.orientation.x, v.orientation.y, v.orientation.z, v.orientation.w] });
  }));
}
"""


# --- prerequisites -------------------------------------------------------------------------------


def chromium_path() -> str:
    path = shutil.which("chromium")
    if path is None and Path("/usr/bin/chromium").exists():
        path = "/usr/bin/chromium"
    if path is None:
        pytest.fail(f"Debian's chromium is not installed (apt-get install chromium); {SETUP_HINT}")
    return path


def require_build() -> Path:
    """The built page; fails when it is missing or older than its sources."""
    index = DIST / "index.html"
    if not index.is_file():
        pytest.fail(f"the WebXR client is not built ({index} missing); {SETUP_HINT}")
    built = index.stat().st_mtime
    sources = [WEBXR / "index.html", WEBXR / "vite.config.js", WEBXR / "package-lock.json",
               *(WEBXR / "src").rglob("*")]  # fmt: skip
    stale = [s for s in sources if s.is_file() and s.stat().st_mtime > built + 1.0]
    if stale:
        pytest.fail(f"the WebXR build is older than {stale[0].relative_to(ROOT)}; rebuild it: "
                    "cd hal/quest/webxr && npm ci && npm run build")  # fmt: skip
    if not IWER_JS.is_file():
        pytest.fail(f"IWER is not installed ({IWER_JS} missing); {SETUP_HINT}")
    return DIST


def wait_until(read: Callable[[], Any], ok: Callable[[Any], bool], timeout_s: float,
               what: str) -> Any:  # fmt: skip
    """Call ``read`` until ``ok(value)``; fail with the last value after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    value = None
    while time.monotonic() < deadline:
        value = read()
        if value is not None and ok(value):
            return value
        time.sleep(0.01)
    pytest.fail(f"timed out after {timeout_s} s waiting for {what}; last value: {value!r}")


def next_sample(link: QuestHeadsetLink, ok: Callable[[HeadsetSample], bool], what: str,
                timeout_s: float = 5.0) -> HeadsetSample:  # fmt: skip
    sample: HeadsetSample = wait_until(lambda: link.read_next(0.1), ok, timeout_s, what)
    return sample


def track_from_webxr(position: list[float], quat_xyzw: list[float]) -> np.ndarray:
    """T_track = C · T_webxr · Cᵀ (docs/protocol.md), computed here from the quaternion."""
    x, y, z, w = quat_xyzw
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = position
    C = np.eye(4)
    C[:3, :3] = C_TRACK_WEBXR
    return C @ T @ C.T


def yaw_pitch_quat(yaw: float, pitch: float) -> list[float]:
    """WebXR quaternion (x, y, z, w): yaw about +y, then pitch about the new +x."""
    cy, sy, cp, sp = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(pitch / 2), math.sin(pitch / 2)
    return [cy * sp, sy * cp, -sy * sp, cy * cp]


def _rgb(png: Path) -> np.ndarray:
    import cv2

    image = cv2.imread(str(png), cv2.IMREAD_COLOR)
    assert image is not None, f"cannot read {png}"
    return image[130:540, :, ::-1].astype(int)  # robot area of the 1000x700 preview, RGB


def robot_pixels(png: Path) -> tuple[float, float]:
    """Fractions of the robot area drawn as grey links and as the blue end effector."""
    r, g, b = np.moveaxis(_rgb(png), -1, 0)
    grey = (r > 80) & (np.abs(r - b) < 40) & (np.abs(r - g) < 30)
    blue = (b > 120) & (b - r > 60)
    return float(grey.mean()), float(blue.mean())


def red_pixels(png: Path) -> float:
    r, g, b = np.moveaxis(_rgb(png), -1, 0)
    return float(((r > 120) & (r - g > 60) & (r - b > 60)).mean())


# --- fixtures ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def link() -> Iterator[QuestHeadsetLink]:
    """The console's headset link on loopback, serving the built page and /model.json."""
    dist = require_build()
    config = QuestConfig(port=0, static_dir=str(dist), token=secrets.token_urlsafe(12))
    with QuestHeadsetLink(config, model=robot_model_json) as headset:
        yield headset


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    exe = chromium_path()
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=exe, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture(scope="module")
def xr_page(browser: Browser, link: QuestHeadsetLink) -> Iterator[Page]:
    """The page in an emulated immersive-ar session, paired with the console."""
    errors: list[str] = []
    page = open_xr_page(browser, link.page_url, IWER_BOOT, errors)
    yield page
    page.close()
    assert not errors, f"the page logged errors: {errors[:5]}"


def open_xr_page(browser: Browser, url: str, boot: str, errors: list[str]) -> Page:
    """A new page at ``url`` with IWER (booted by ``boot``), in an immersive-ar session."""
    page = browser.new_page(viewport={"width": 640, "height": 480})
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.add_init_script(IWER_JS.read_text(encoding="utf-8") + boot)
    page.goto(url)
    page.wait_for_function("window.armimic && (armimic.ready || armimic.error)", timeout=20_000)
    assert page.evaluate("armimic.error") is None
    assert page.evaluate("armimic.xr.supported") is True
    page.wait_for_function("armimic.link && armimic.link.state === 'ready'", timeout=10_000)
    page.click("#enter-xr")  # a real click: XR needs a user gesture
    page.wait_for_function("armimic.mode === 'xr' || armimic.error", timeout=10_000)
    assert page.evaluate("armimic.error") is None
    return page


def set_pose(page: Page, target: str, position: list[float], quat: list[float]) -> None:
    """target: 'head' (the device), 'hand' (right hand) or 'controller' (left controller)."""
    page.evaluate(
        """([target, p, q]) => {
          const d = window.__iwer;
          const obj = { head: d, hand: d.hands.right, controller: d.controllers.left }[target];
          obj.position.set(p[0], p[1], p[2]);
          obj.quaternion.set(q[0], q[1], q[2], q[3]);
        }""",
        [target, position, quat],
    )


def set_controller(page: Page, **buttons: float) -> None:
    """Left controller: trigger, squeeze, x-button, y-button values; stick=(x, y) gamepad axes."""
    page.evaluate(
        """(b) => {
          const c = window.__iwer.controllers.left;
          for (const [id, v] of Object.entries(b)) {
            if (id === 'stick') c.updateAxes('thumbstick', v[0], v[1]);
            else c.updateButtonValue(id, v);
          }
        }""",
        {k.replace("_", "-"): v for k, v in buttons.items()},
    )


# --- tests ---------------------------------------------------------------------------------------


def test_page_enters_ar_with_hand_tracking_and_reads_hand_and_controller(xr_page: Page) -> None:
    xr = xr_page.evaluate("armimic.xr")
    assert xr["sessionMode"] == "immersive-ar"
    assert "hand-tracking" in xr["features"]
    assert xr["refSpace"] == "local-floor"
    xr_page.wait_for_function("armimic.sources.hand && armimic.sources.controller", timeout=5000)
    assert xr_page.evaluate("armimic.sources.controllerSeenIn") == "inputSources"
    # IWER does not implement tracked-sources: the page must say so on screen, not fail.
    notices = xr_page.evaluate("armimic.notices")
    assert any("tracked-sources not granted" in n for n in notices), notices
    assert any("tracked-sources" in line for line in xr_page.evaluate("armimic.hud.lines"))


def test_console_receives_valid_samples_in_the_protocol_frame(
    xr_page: Page, link: QuestHeadsetLink
) -> None:
    head_p, head_q = [0.2, 1.55, 0.1], yaw_pitch_quat(0.6, -0.3)
    hand_p, hand_q = [0.15, 1.2, -0.35], yaw_pitch_quat(-0.4, 0.5)
    set_pose(xr_page, "head", head_p, head_q)
    set_pose(xr_page, "hand", hand_p, hand_q)
    set_controller(xr_page, trigger=0.0, squeeze=0.0, x_button=0, y_button=0, stick=(0.0, 0.0))
    truth = xr_page.evaluate(READ_XR_TRUTH)
    assert truth["names"] == list(HAND_JOINT_NAMES)
    T_head = track_from_webxr(truth["head"], truth["headQ"])
    assert np.allclose(T_head, track_from_webxr(head_p, head_q), atol=1e-6)  # IWER did as told
    C = C_TRACK_WEBXR
    joints_track = np.asarray(truth["joints"]) @ C.T

    def matches(s: HeadsetSample) -> bool:
        return (s.hand_joints is not None
                and np.allclose(s.hand_joints, joints_track, atol=F32_TOL)
                and np.allclose(s.T_head, T_head, atol=F32_TOL))  # fmt: skip

    first = next_sample(link, matches, "a sample with the emulated head and hand poses")
    samples = [first]
    while len(samples) < 20:
        s = link.read_next(1.0)
        assert s is not None, "the page stopped sending samples"
        samples.append(s)
    seqs = [s.seq for s in samples]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert all(b.headset_t_ns > a.headset_t_ns for a, b in itertools.pairwise(samples))
    for s in samples:
        assert s.T_wrist is not None and s.hand_joints is not None
        assert s.hand_joints.shape == (25, 3) and np.all(np.isfinite(s.hand_joints))
        assert s.hand_confidence == pytest.approx(1.0)
        R = s.T_head[:3, :3]
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-5)
        # The wrist pose is the first joint; thumb and index tips a hand's span apart.
        assert np.allclose(s.T_wrist[:3, 3], s.hand_joints[0], atol=F32_TOL)
        assert 0.005 < np.linalg.norm(s.hand_joints[THUMB_TIP] - s.hand_joints[INDEX_TIP]) < 0.2
    # z is up in track: the head (1.55 m above the floor in WebXR y) is 1.55 m up; x forward is
    # WebXR -z; y left is WebXR -x.
    assert first.T_head[:3, 3] == pytest.approx([-0.1, -0.2, 1.55], abs=F32_TOL)
    # Moving the hand 10 cm to the WebXR right (+x) moves every joint 10 cm to track -y.
    set_pose(xr_page, "hand", [hand_p[0] + 0.1, hand_p[1], hand_p[2]], hand_q)
    assert first.hand_joints is not None
    expected = first.hand_joints + np.array([0.0, -0.1, 0.0])
    moved = next_sample(
        link,
        lambda s: s.hand_joints is not None and np.allclose(s.hand_joints, expected, atol=1e-4),
        "every joint moved 0.1 m along track -y",
    )
    assert moved.T_wrist is not None and first.T_wrist is not None
    assert np.allclose(moved.T_wrist[:3, :3], first.T_wrist[:3, :3], atol=1e-5)
    health = link.health()
    assert health.rejected == 0, health.rejected_by_code
    assert health.samples >= 20 and health.connected


def test_controller_trigger_grip_and_joystick_reach_the_console(
    xr_page: Page, link: QuestHeadsetLink
) -> None:
    set_controller(xr_page, trigger=0.75, squeeze=0.5, stick=(0.25, -0.5))
    s = next_sample(link, lambda s: s.controller.trigger > 0.7, "trigger 0.75")
    assert s.controller.trigger == pytest.approx(0.75, abs=1e-6)
    assert s.controller.grip == pytest.approx(0.5, abs=1e-6)
    # Gamepad +y is towards the user; the protocol's joystick +y is forward.
    assert s.controller.joystick == pytest.approx((0.25, 0.5), abs=F32_TOL)
    assert not s.controller.x and not s.controller.y
    assert s.hand_joints is not None  # the hand stays tracked while the controller is used
    set_controller(xr_page, trigger=0.0, squeeze=0.0, stick=(0.0, 0.0))
    next_sample(link, lambda s: s.controller.trigger == 0.0, "trigger released")


def test_hand_lost_sends_no_hand_and_says_so(xr_page: Page, link: QuestHeadsetLink) -> None:
    xr_page.evaluate("window.__iwer.hands.right.connected = false")
    try:
        s = next_sample(link, lambda s: s.T_wrist is None, "a sample without the hand")
        assert s.hand_joints is None and s.hand_confidence == 0.0 and not s.hand_tracked
        assert s.controller is not None  # the controller is still read
        xr_page.wait_for_function(
            "armimic.notices.some((n) => n.startsWith('Right hand not seen'))", timeout=3000
        )
    finally:
        xr_page.evaluate("window.__iwer.hands.right.connected = true")
    next_sample(link, lambda s: s.T_wrist is not None, "the hand back")
    xr_page.wait_for_function(
        "!armimic.notices.some((n) => n.startsWith('Right hand not seen'))", timeout=3000
    )


def test_y_and_x_edges_reach_the_console_and_toggle_recording(
    xr_page: Page, link: QuestHeadsetLink
) -> None:
    """The console's QuestHeadsetLink sees each Y/X edge; the console-side Responder (the
    session-engine stand-in of ``armimic headset serve --answer``) turns them into the
    recording flag, and the page shows what the console answers."""
    set_controller(xr_page, x_button=0, y_button=0)
    next_sample(link, lambda s: not s.controller.x and not s.controller.y, "X and Y up")
    set_controller(xr_page, y_button=1)
    next_sample(link, lambda s: s.controller.y and not s.controller.x, "Y down")
    set_controller(xr_page, y_button=0, x_button=1)
    next_sample(link, lambda s: s.controller.x and not s.controller.y, "Y up, X down")
    set_controller(xr_page, x_button=0)
    next_sample(link, lambda s: not s.controller.x and not s.controller.y, "X up")

    responder = Responder(link.server)
    responder.start()
    try:
        xr_page.wait_for_function("armimic.feedback.last?.recording === 'idle'", timeout=5000)
        set_controller(xr_page, y_button=1)
        wait_until(lambda: responder.recording, bool, 5.0, "the console to start recording on Y")
        set_controller(xr_page, y_button=0)
        xr_page.wait_for_function("armimic.recordingDot === 'filled'", timeout=5000)
        assert "REC" in xr_page.evaluate("armimic.hud.lines")[1]
        set_controller(xr_page, x_button=1)
        wait_until(lambda: not responder.recording, bool, 5.0, "the console to stop on X")
        set_controller(xr_page, x_button=0)
        xr_page.wait_for_function("armimic.recordingDot === 'none'", timeout=5000)
        assert "not recording" in xr_page.evaluate("armimic.hud.lines")[1]
    finally:
        responder.stop()
    # The page reports the round trip of each feedback (rtt_us) back to the console.
    assert link.health().rtt_ms_p50 is not None


def test_y_starts_and_x_stops_an_episode_in_the_live_session(
    xr_page: Page, link: QuestHeadsetLink, tmp_path: Path
) -> None:
    """Y/X on the emulated controller start and end an episode in the console's live session
    engine (sessions.live.LiveSession over this QuestHeadsetLink); the page shows its state."""
    from sessions.live import LiveConfig, LiveSession
    from sessions.tracking import make_tracker

    # Place the robot base so that the hand's TCP target is a comfortable pose of the arm.
    set_pose(xr_page, "hand", [0.15, 1.2, -0.35], yaw_pitch_quat(0.0, -0.6))
    wrist_now = C_TRACK_WEBXR @ np.asarray(xr_page.evaluate(READ_XR_TRUTH)["joints"][0])
    wrist = next_sample(
        link,
        lambda s: s.T_wrist is not None and np.allclose(s.T_wrist[:3, 3], wrist_now, atol=1e-4),
        "the wrist at its new pose",
    ).T_wrist
    assert wrist is not None
    tracker = make_tracker("robot")
    q_target = np.array([0.0, -1.2, 1.3, -1.7, -1.57, 0.0])
    T_target = wrist @ tracker.default_wrist_tcp()
    T_base = T_target @ np.linalg.inv(fk(q_target, tracker.tcp()))
    config = LiveConfig(data_dir=str(tmp_path / "data"), task="pickplace", T_track_base=T_base)
    session = LiveSession(Devices(headset=link), config)
    set_controller(xr_page, x_button=0, y_button=0)
    session.start()
    try:
        xr_page.wait_for_function(
            "armimic.base.fromConsole && armimic.feedback.last.recording === 'idle'", timeout=5000
        )
        assert session.capture is None
        # The session tracks the hand: the drawn TCP sits on the hand's TCP target.
        xr_page.wait_for_function("armimic.feedback.last.state === 'tracking'", timeout=5000)
        tcp_scene = xr_page.evaluate("armimic.robot.tcpScene")
        assert np.allclose(tcp_scene, C_TRACK_WEBXR.T @ T_target[:3, 3], atol=2e-3), tcp_scene
        set_controller(xr_page, y_button=1)
        wait_until(lambda: session.capture, bool, 5.0, "the live session to start on Y")
        set_controller(xr_page, y_button=0)
        xr_page.wait_for_function("armimic.recordingDot === 'filled'", timeout=5000)
        assert "REC" in xr_page.evaluate("armimic.hud.lines")[1]
        time.sleep(0.5)  # a few 10 Hz frames
        assert session.capture is not None  # releasing Y does not stop it
        set_controller(xr_page, x_button=1)
        wait_until(lambda: session.finished, bool, 5.0, "the live session to stop on X")
        set_controller(xr_page, x_button=0)
        xr_page.wait_for_function("armimic.recordingDot === 'none'", timeout=5000)
        assert "not recording" in xr_page.evaluate("armimic.hud.lines")[1]
    finally:
        session.stop()
    assert not session.errors, session.errors
    (record,) = session.finished
    assert record.task == "pickplace" and record.modality == "robot"
    assert record.frames >= 2, record  # recorded at 10 Hz while Y..X
    assert (Path(session.root) / record.file).is_file()
    assert [r.id for r in session.store.episodes()] == [record.id]


def test_feedback_moves_the_rendered_robot_and_colours_the_end_effector(
    xr_page: Page, link: QuestHeadsetLink
) -> None:
    q = np.array([0.4, -1.2, 1.1, -1.5, -1.4, 0.7])
    T_base = np.eye(4)
    c, s_ = math.cos(0.5), math.sin(0.5)
    T_base[:3, :3] = [[c, -s_, 0], [s_, c, 0], [0, 0, 1]]
    T_base[:3, 3] = [0.6, 0.1, 0.75]  # 0.6 m ahead, on a 0.75 m table
    assert link.read_next(2.0) is not None
    before = xr_page.evaluate("armimic.feedback.received")
    link.send_feedback(Feedback(q=q, state="tracking", solution_index=1, n_solutions=8,
                                recording="recording", T_track_base=T_base, gripper=0.25))
    xr_page.wait_for_function(f"armimic.feedback.received > {before}", timeout=5000)
    robot = xr_page.evaluate("armimic.robot")
    assert np.allclose(robot["q"], q, atol=F32_TOL), robot["q"]  # read back from the drawn links
    assert robot["eeColor"] == EE_OK and robot["infeasible"] is False
    # The drawn TCP is the console's FK: same geometry from /model.json.
    T_tcp = fk(q, DEFAULT_TCP)
    assert np.allclose(robot["tcp"], T_tcp[:3, 3], atol=1e-4)
    # ... placed where the console put the base: scene (WebXR) = Cᵀ · track.
    tcp_track = (T_base @ T_tcp)[:3, 3]
    assert np.allclose(robot["tcpScene"], C_TRACK_WEBXR.T @ tcp_track, atol=1e-4)
    # Fingers drawn at the console's gripper opening (capsules are defined fully open).
    finger_r = next(c.radius for c in LINK_CAPSULES if c.name == "finger_left")
    assert robot["fingerGap"] == pytest.approx(0.25 * GRIPPER.stroke + 2 * finger_r, abs=1e-6)
    hud = xr_page.evaluate("armimic.hud")
    assert hud["lines"][0] == "TRACKING" and "IK 2/8" in hud["lines"][1]
    assert xr_page.evaluate("armimic.recordingDot") == "filled"

    q2 = np.array([-0.3, -1.8, 1.9, -0.7, -1.57, 0.0])
    assert link.read_next(2.0) is not None
    before = xr_page.evaluate("armimic.feedback.received")
    link.send_feedback(Feedback(q=q2, state="infeasible", reason="environment_collision",
                                solution_index=0, n_solutions=4, recording="paused"))
    xr_page.wait_for_function(f"armimic.feedback.received > {before}", timeout=5000)
    robot = xr_page.evaluate("armimic.robot")
    assert np.allclose(robot["q"], q2, atol=F32_TOL)
    assert robot["eeColor"] == EE_INFEASIBLE and robot["infeasible"] is True
    lines = xr_page.evaluate("armimic.hud.lines")
    assert lines[0] == "INFEASIBLE (environment collision)" and "IK 1/4" in lines[1]
    assert xr_page.evaluate("armimic.recordingDot") == "hollow"  # paused
    assert xr_page.evaluate("armimic.held") is None

    # Awaiting realignment: still red, and a marker where the robot holds the TCP.
    T_held = T_base @ fk(q2, DEFAULT_TCP)
    assert link.read_next(2.0) is not None
    before = xr_page.evaluate("armimic.feedback.received")
    link.send_feedback(Feedback(q=q2, state="awaiting_realign", held_T_track_tcp=T_held,
                                solution_index=0, n_solutions=4, recording="paused"))
    xr_page.wait_for_function(f"armimic.feedback.received > {before}", timeout=5000)
    assert xr_page.evaluate("armimic.robot.eeColor") == EE_INFEASIBLE
    held = xr_page.evaluate("armimic.held")
    assert held is not None and np.allclose(held, C_TRACK_WEBXR.T @ T_held[:3, 3], atol=1e-4)
    assert xr_page.evaluate("armimic.hud.lines")[0] == "MOVE HAND BACK TO THE ROBOT"

    assert link.read_next(2.0) is not None
    link.send_feedback(Feedback(q=q, state="tracking", solution_index=0, n_solutions=8))
    xr_page.wait_for_function(f"armimic.robot.eeColor === '{EE_OK}'", timeout=5000)
    assert xr_page.evaluate("armimic.held") is None


def test_preview_mode_renders_the_robot_without_xr(
    browser: Browser, link: QuestHeadsetLink, tmp_path: Path
) -> None:
    """?preview=1 on a normal page: the same robot view; its screenshot is docs/img/."""
    page = browser.new_page(viewport={"width": 1000, "height": 700})
    try:
        page.goto(link.page_url + "&preview=1")
        page.wait_for_function("window.armimic && (armimic.ready || armimic.error)",
                               timeout=20_000)  # fmt: skip
        assert page.evaluate("armimic.error") is None
        assert page.evaluate("armimic.mode") == "preview"
        assert page.evaluate("armimic.xr.supported") is False
        assert np.allclose(page.evaluate("armimic.robot.q"), Q_HOME, atol=1e-6)
        page.evaluate(
            """armimic.applyFeedback({q: [0.3, -1.9, 1.6, -1.3, -1.57, 0.2], state: 'tracking',
               reason: null, solution: 3, n_solutions: 8, recording: 'recording',
               text: 'pick-place: episode 4'})"""
        )
        page.wait_for_timeout(300)
        shot = tmp_path / "preview.png"
        page.screenshot(path=str(shot))
        # The robot is drawn: grey semi-transparent links and the blue end effector, between
        # the status panel (top left) and the HUD (bottom); then red when infeasible.
        links, ee = robot_pixels(shot)
        assert links > 0.01 and ee > 0.005, f"links {links:.4f}, end effector {ee:.4f}"
        page.evaluate("armimic.applyFeedback({q: [0.3, -1.9, 1.6, -1.3, -1.57, 0.2], "
                      "state: 'infeasible', reason: 'unreachable', solution: 3, n_solutions: 8, "
                      "recording: 'paused'})")  # fmt: skip
        page.wait_for_timeout(300)
        red = tmp_path / "preview-red.png"
        page.screenshot(path=str(red))
        assert robot_pixels(red)[1] < 0.1 * ee and red_pixels(red) > 0.5 * ee
        if os.environ.get("ARMIMIC_UPDATE_DOCS") == "1":
            SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(shot, SCREENSHOT)
    finally:
        page.close()


def test_controller_from_tracked_sources_and_the_ws_parameter(
    browser: Browser, link: QuestHeadsetLink
) -> None:
    """Where the browser grants tracked-sources, the left controller is read from
    session.trackedSources; ?ws= points the page at another link (same token) than its origin."""
    config = QuestConfig(port=0, token=link.token)
    with QuestHeadsetLink(config) as other:
        errors: list[str] = []
        page = open_xr_page(browser, f"{link.page_url}&ws={other.url}", IWER_BOOT_TRACKED_SOURCES,
                            errors)  # fmt: skip
        try:
            assert "tracked-sources" in page.evaluate("armimic.xr.features")
            page.wait_for_function("armimic.sources.hand && armimic.sources.controller",
                                   timeout=5000)  # fmt: skip
            assert not any("tracked-sources" in n for n in page.evaluate("armimic.notices"))
            sources = page.evaluate("armimic.sources")
            assert sources["handSeenIn"] == "inputSources"
            assert sources["controllerSeenIn"] == "trackedSources"
            set_controller(page, trigger=0.4, stick=(-1.0, 1.0))
            s = next_sample(other, lambda s: s.controller.trigger > 0.3, "trigger 0.4")
            assert s.controller.joystick == pytest.approx((-1.0, -1.0), abs=F32_TOL)
            assert s.hand_joints is not None and np.all(np.isfinite(s.hand_joints))
            assert other.health().rejected == 0
        finally:
            page.close()
        assert not errors, errors[:5]


def test_falls_back_to_what_the_browser_grants_and_says_so(
    browser: Browser, link: QuestHeadsetLink
) -> None:
    """No immersive-ar and no hand tracking: the page runs immersive-vr, lists both on screen and
    still streams the head and the controller (without a hand)."""
    config = QuestConfig(port=0, token=link.token)
    with QuestHeadsetLink(config) as other:
        errors: list[str] = []
        page = open_xr_page(browser, f"{link.page_url}&ws={other.url}", IWER_BOOT_DEGRADED, errors)
        try:
            assert page.evaluate("armimic.xr.sessionMode") == "immersive-vr"
            assert "hand-tracking" not in page.evaluate("armimic.xr.features")
            page.wait_for_function("armimic.notices.length >= 3", timeout=5000)
            notices = page.evaluate("armimic.notices")
            for text in ("No passthrough", "Hand tracking NOT granted", "Right hand not seen"):
                assert any(n.startswith(text) for n in notices), (text, notices)
            assert page.evaluate("armimic.hud.lines").count(notices[0]) == 1  # on the HUD too
            assert page.evaluate("document.getElementById('notices').textContent").startswith(
                "No passthrough"
            )
            set_controller(page, trigger=0.6)
            s = next_sample(other, lambda s: s.controller.trigger > 0.5, "trigger 0.6")
            assert s.T_wrist is None and s.hand_joints is None and s.hand_confidence == 0.0
            assert other.health().rejected == 0
        finally:
            page.close()
        assert not errors, errors[:5]
