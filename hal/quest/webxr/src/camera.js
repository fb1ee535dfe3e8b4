// Egocentric images from the headset's passthrough camera. The Quest Browser gives a page the
// camera feed through MediaDevices.getUserMedia once the operator grants its "headset cameras"
// permission (Meta's Immersive Web SDK "Camera access" guide: the passthrough cameras are
// ordinary video inputs, the back/environment-facing ones). The browser exposes no intrinsics
// and no lens pose, so the images go out without them (docs/protocol.md).
//
// Every ~100 ms a video frame is taken (requestVideoFrameCallback: its metadata.captureTime is
// the exposure, on the same performance.now() clock as the XR frame times) and encoded to JPEG
// in a Worker (OffscreenCanvas.convertToBlob), so the render loop never waits for it. The image
// goes out with the head pose of the XR frame closest to its exposure, once an XR frame at or
// after the exposure has run (the frame callback comes before that tick's XR frame, which may
// be the closest).

import { CAMERA_ON } from './protocol.js';

/** Target image period [ms] (~10 Hz). */
export const IMAGE_PERIOD_MS = 100;
/** Frames are taken on a schedule, one per period: a frame up to this share of a period early
 * is on time (so a 20 or 30 fps camera gives every 2nd or 3rd frame, not every 3rd or 4th), and
 * a frame skipped (encoder busy, no pose) is made up by the next one. */
const EARLY_SHARE = 0.15;
const JPEG_QUALITY = 0.85;
/** An image whose nearest XR frame is further from its exposure than this [ms] is not sent. */
export const POSE_MATCH_MS = 50;
const POSE_HISTORY = 64;
/** Without a requestVideoFrameCallback for this long [ms], frames are taken on a timer. */
const FRAME_CALLBACK_WATCHDOG_MS = 1000;

/** What the page asks for: the environment-facing (passthrough) camera at 640x480 (one of the
 * Quest 3 passthrough camera's sizes, and the size of the mock world's views), which keeps the
 * JPEG work at 10 Hz small next to the render loop. */
export const CAMERA_CONSTRAINTS = {
  audio: false,
  video: {
    facingMode: { ideal: 'environment' },
    width: { ideal: 640 },
    height: { ideal: 480 },
    frameRate: { ideal: 30 },
  },
};

/** Why getUserMedia failed, in the operator's words. */
export function cameraErrorReason(err) {
  const reasons = {
    NotAllowedError: 'permission denied',
    NotFoundError: 'no camera found',
    NotReadableError: 'camera in use by another app or unavailable',
    OverconstrainedError: 'no camera matches the requested format',
    SecurityError: 'camera blocked in this context (not a secure page?)',
    AbortError: 'camera start aborted',
  };
  const name = err && err.name ? err.name : 'Error';
  return reasons[name] ?? `${name}: ${err && err.message ? err.message : String(err)}`;
}

/** What the browser lacks for images, or null when it has everything. */
export function missingCameraFeature(win = globalThis) {
  if (!win.navigator?.mediaDevices?.getUserMedia) {
    return 'this browser has no camera API (MediaDevices.getUserMedia)';
  }
  if (typeof win.OffscreenCanvas === 'undefined' || typeof win.Worker === 'undefined' ||
      typeof win.createImageBitmap === 'undefined') {
    return 'this browser cannot encode JPEG off the render loop (OffscreenCanvas, Worker)';
  }
  return null;
}

/** Head poses of recent XR frames (t [ms, performance.now()], 7 numbers in track). */
export class PoseHistory {
  constructor(size = POSE_HISTORY) {
    this.size = size;
    this.items = [];
    this.listeners = [];
  }

  /** fn() after each push. */
  subscribe(fn) {
    this.listeners.push(fn);
  }

  push(tMs, head) {
    this.items.push({ tMs, head });
    if (this.items.length > this.size) this.items.shift();
    for (const fn of this.listeners) fn();
  }

  /** Time [ms] of the newest XR frame, or -Infinity. */
  get newestMs() {
    return this.items.length ? this.items[this.items.length - 1].tMs : -Infinity;
  }

  /** The XR frame closest to tMs: {tMs, head, dtMs}, or null when there is none. */
  closest(tMs) {
    let best = null;
    for (const item of this.items) {
      const dtMs = Math.abs(item.tMs - tMs);
      if (!best || dtMs < best.dtMs) best = { ...item, dtMs };
    }
    return best;
  }
}

/**
 * The video's current frame, transferable to the encoder: a VideoFrame where the browser has
 * WebCodecs (a reference to the decoded frame: the colour conversion happens in the worker), else
 * an ImageBitmap (converted here, asynchronously).
 */
function grabFrame(video) {
  if (typeof VideoFrame === 'function') {
    try {
      return Promise.resolve(new VideoFrame(video));
    } catch {
      // no frame yet or not supported for this source: fall back
    }
  }
  return createImageBitmap(video);
}

export class HeadCamera {
  /**
   * poses: PoseHistory filled by the XR loop; onImage({tMs, jpeg: Uint8Array, head}) sends one
   * image (returns whether it went out); onStatus(state) on every state change; container: where
   * the live video goes (a small preview on the 2D panel; frame callbacks need it in the page).
   */
  constructor({ poses, onImage, onStatus = () => {}, container = null,
    periodMs = IMAGE_PERIOD_MS }) {
    this.poses = poses;
    poses.subscribe(() => this._flush());
    this.container = container;
    this.onImage = onImage;
    this.onStatus = onStatus;
    this.periodMs = periodMs;
    this.video = null;
    this.worker = null;
    this.track = null;
    this.busy = false;
    this.pending = null; // exposure [ms] of the frame in the encoder
    this.encoded = null; // {tMs, jpeg} waiting for an XR frame at or after its exposure
    this.nextDueMs = -Infinity; // exposure time [ms] of the next frame to take
    this.lastCallbackMs = null;
    this.timer = null;
    this.state = {
      status: 'idle', // idle | starting | on | off
      reason: null, // when off: why
      label: null,
      width: null,
      height: null,
      timing: null, // 'captureTime' | 'presentationTime' | 'timer': what stamps the exposure
      frames: 0, // camera frames seen
      encoded: 0,
      sent: 0,
      skipped: { busy: 0, noPose: 0, notSent: 0 },
      lastPoseDtMs: null,
      lastError: null,
    };
  }

  /** The sample's `camera` field: CAMERA_ON, or why no images are sent. */
  get protocolStatus() {
    if (this.state.status === 'on') return CAMERA_ON;
    if (this.state.status === 'off') return this.state.reason;
    return 'waiting for the headset-cameras permission';
  }

  /** One line for the HUD and the panel. */
  get text() {
    const s = this.state;
    if (s.status === 'on') return `camera: on (${s.width}x${s.height}, ~${Math.round(1000 / this.periodMs)} Hz)`;
    if (s.status === 'off') return `no headset camera: ${s.reason}`;
    return 'camera: asking for the headset-cameras permission';
  }

  _set(changes) {
    Object.assign(this.state, changes);
    this.onStatus(this.state);
  }

  off(reason) {
    this._stop();
    this._set({ status: 'off', reason });
  }

  /** Ask for the camera (the permission prompt) and start taking frames. */
  async start() {
    const missing = missingCameraFeature();
    if (missing) {
      this.off(missing);
      return;
    }
    this._set({ status: 'starting', reason: null });
    let stream;
    try {
      stream = await navigator.mediaDevices.getUserMedia(CAMERA_CONSTRAINTS);
    } catch (err) {
      this.off(cameraErrorReason(err));
      return;
    }
    const [track] = stream.getVideoTracks();
    if (!track) {
      this.off('no camera found');
      return;
    }
    this.track = track;
    track.addEventListener('ended', () => this.off('camera stopped (track ended)'));
    const video = document.createElement('video');
    video.muted = true;
    video.playsInline = true;
    video.srcObject = stream;
    this.video = video;
    if (this.container) this.container.appendChild(video);
    try {
      await video.play();
    } catch (err) {
      this.off(`camera video does not play: ${err.message}`);
      return;
    }
    this.worker = new Worker(new URL('./jpeg-worker.js', import.meta.url), { type: 'module' });
    this.worker.onmessage = (ev) => this._encoded(ev.data);
    this.worker.onerror = (ev) => this.off(`JPEG encoder failed: ${ev.message}`);
    const settings = track.getSettings();
    this._set({
      status: 'on',
      label: track.label,
      width: settings.width ?? video.videoWidth,
      height: settings.height ?? video.videoHeight,
    });
    if (typeof video.requestVideoFrameCallback === 'function') {
      this.lastCallbackMs = performance.now(); // the watchdog's grace for the first frame
      video.requestVideoFrameCallback((now, meta) => this._onVideoFrame(now, meta));
      this.timer = setInterval(() => this._watchdog(), FRAME_CALLBACK_WATCHDOG_MS / 2);
    } else {
      this._useTimer();
    }
  }

  _stop() {
    clearInterval(this.timer);
    this.timer = null;
    if (this.track) this.track.stop();
    this.track = null;
    if (this.worker) this.worker.terminate();
    this.worker = null;
    this.busy = false;
    this.pending = null;
    this.encoded = null;
  }

  /** requestVideoFrameCallback stopped (or never started) while the track lives: use a timer. */
  _watchdog() {
    const since = performance.now() - (this.lastCallbackMs ?? -Infinity);
    if (this.state.status === 'on' && since > FRAME_CALLBACK_WATCHDOG_MS) this._useTimer();
  }

  _useTimer() {
    clearInterval(this.timer);
    this.state.timing = 'timer';
    this.timer = setInterval(() => this._take(performance.now(), 'timer'), this.periodMs);
  }

  _onVideoFrame(now, meta) {
    if (this.state.status !== 'on' || this.state.timing === 'timer') return;
    this.lastCallbackMs = now;
    this.video.requestVideoFrameCallback((n, m) => this._onVideoFrame(n, m));
    const hasCapture = Number.isFinite(meta.captureTime);
    this._take(hasCapture ? meta.captureTime : meta.presentationTime,
      hasCapture ? 'captureTime' : 'presentationTime');
  }

  /** A camera frame exposed at tMs [ms, performance.now()]: encode and send it, or skip it. */
  _take(tMs, timing) {
    this.state.frames += 1;
    this.state.timing = timing;
    if (tMs < this.nextDueMs - EARLY_SHARE * this.periodMs) return;
    if (this.busy) {
      this.state.skipped.busy += 1;
      return;
    }
    if (tMs - this.poses.newestMs > POSE_MATCH_MS) {
      this.state.skipped.noPose += 1; // not in XR, or the XR loop stalled
      return;
    }
    // On schedule; after a stall, one short interval at most instead of a burst.
    this.nextDueMs = Math.max(this.nextDueMs + this.periodMs, tMs + this.periodMs / 2);
    this.busy = true; // until this frame is sent or dropped: one in flight
    this.pending = tMs;
    grabFrame(this.video).then(
      (frame) => {
        if (!this.worker) {
          frame.close();
          return;
        }
        this.worker.postMessage({ id: tMs, frame, quality: JPEG_QUALITY }, [frame]);
      },
      (err) => {
        this.busy = false;
        this.pending = null;
        this.state.lastError = `grabbing a frame: ${err.message}`;
      },
    );
  }

  _encoded({ id, jpeg, error }) {
    if (error) {
      this.off(`JPEG encoding failed: ${error}`);
      return;
    }
    if (this.pending !== id) return; // from before a restart
    this.pending = null;
    this.state.encoded += 1;
    this.encoded = { tMs: id, jpeg: new Uint8Array(jpeg) };
    this._flush();
  }

  /** Send the encoded image once an XR frame at or after its exposure ran (or drop it when no
   * frame is near enough). */
  _flush() {
    const image = this.encoded;
    if (!image || this.poses.newestMs < image.tMs) return;
    this.encoded = null;
    this.busy = false;
    const pose = this.poses.closest(image.tMs);
    if (!pose || pose.dtMs > POSE_MATCH_MS) {
      this.state.skipped.noPose += 1;
      return;
    }
    this.state.lastPoseDtMs = pose.dtMs;
    if (this.onImage({ tMs: image.tMs, jpeg: image.jpeg, head: pose.head })) {
      this.state.sent += 1;
    } else {
      this.state.skipped.notSent += 1;
    }
  }
}
