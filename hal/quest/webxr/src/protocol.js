// Headset link protocol v1 (docs/protocol.md; the server side is hal/quest/protocol.py).
// One binary WebSocket frame = one msgpack map with type, seq (strictly increasing per
// connection) and t (int ns, sender clock). Arrays are little-endian float32 bin. Poses are
// 7 numbers (px, py, pz [m], qx, qy, qz, qw) in the protocol frame `track` (x forward, y left,
// z up); the page converts from WebXR's y-up frame with webxrToTrack*().

import { decode, encode } from '@msgpack/msgpack';

export const PROTOCOL_VERSION = 1;
export const WS_PATH = '/ws';
export const N_JOINTS = 25;
export const CLIENT_NAME = 'armimic-webxr/0.1';
export const MAX_STR = 256;
/** `camera` value of a sample while the page streams images (hal.quest.protocol.CAMERA_ON). */
export const CAMERA_ON = 'on';

/** WebXR XRHand joint names, in the order the protocol's `joints` array uses. */
export const HAND_JOINT_NAMES = [
  'wrist',
  'thumb-metacarpal', 'thumb-phalanx-proximal', 'thumb-phalanx-distal', 'thumb-tip',
  'index-finger-metacarpal', 'index-finger-phalanx-proximal',
  'index-finger-phalanx-intermediate', 'index-finger-phalanx-distal', 'index-finger-tip',
  'middle-finger-metacarpal', 'middle-finger-phalanx-proximal',
  'middle-finger-phalanx-intermediate', 'middle-finger-phalanx-distal', 'middle-finger-tip',
  'ring-finger-metacarpal', 'ring-finger-phalanx-proximal',
  'ring-finger-phalanx-intermediate', 'ring-finger-phalanx-distal', 'ring-finger-tip',
  'pinky-finger-metacarpal', 'pinky-finger-phalanx-proximal',
  'pinky-finger-phalanx-intermediate', 'pinky-finger-phalanx-distal', 'pinky-finger-tip',
];

// --- frames ----------------------------------------------------------------------------------
// C maps WebXR (x right, y up, z backward) onto track (x forward, y left, z up):
//   p_track = C p_webxr = (-z, -x, y);  T_track = C T_webxr C^T  => q_track = (-qz, -qx, qy, qw).

/** Position [x, y, z] in WebXR -> track. */
export function webxrToTrackPoint(x, y, z) {
  return [-z, -x, y];
}

/** Pose (position + quaternion x, y, z, w) in WebXR -> 7 numbers in track. */
export function webxrToTrackPose(p, q) {
  return [-p.z, -p.x, p.y, -q.z, -q.x, q.y, q.w];
}

/**
 * Column-major 4x4 (THREE.Matrix4.elements order) mapping track coordinates to WebXR
 * coordinates: p_webxr = C^T p_track = (-y, z, -x).
 */
export const WEBXR_FROM_TRACK = [
  0, 0, -1, 0, // column 0: track x (forward) -> webxr -z
  -1, 0, 0, 0, // column 1: track y (left)    -> webxr -x
  0, 1, 0, 0, // column 2: track z (up)      -> webxr +y
  0, 0, 0, 1,
];

// --- encoding --------------------------------------------------------------------------------

/** Little-endian float32 bytes of a list of numbers (NaN allowed where the protocol says so). */
export function f32(values) {
  const out = new Uint8Array(4 * values.length);
  const view = new DataView(out.buffer);
  for (let i = 0; i < values.length; i++) view.setFloat32(4 * i, values[i], true);
  return out;
}

/** Numbers from little-endian float32 bytes. */
export function fromF32(bytes) {
  if (!(bytes instanceof Uint8Array) || bytes.byteLength % 4 !== 0) {
    throw new Error('expected bin of float32');
  }
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const out = new Array(bytes.byteLength / 4);
  for (let i = 0; i < out.length; i++) out[i] = view.getFloat32(4 * i, true);
  return out;
}

export function encodeHello(seq, t, token, channel = 'pose') {
  return encode({
    type: 'hello', seq, t, protocol: PROTOCOL_VERSION, token, channel, client: CLIENT_NAME,
  });
}

const clamp = (v, lo, hi) => Math.min(hi, Math.max(lo, Number.isFinite(v) ? v : 0));

/**
 * A `sample` frame.
 *  head: 7 numbers in track (required); wrist: 7 numbers or null; joints: 75 numbers (NaN for
 *  untracked joints) or null; confidence in [0, 1]; controller: {trigger, grip, x, y, joystick:
 *  [jx, jy]} or null; rttUs: last measured round trip [us] or null; camera: CAMERA_ON while
 *  images stream, else why none are sent (<= 256 characters), or null to say nothing.
 */
export function encodeSample(seq, t, { head, wrist, joints, confidence, controller, rttUs, camera }) {
  const msg = {
    type: 'sample',
    seq,
    t,
    head: f32(head),
    wrist: wrist ? f32(wrist) : null,
    joints: joints ? f32(joints) : null,
    confidence: clamp(confidence, 0, 1),
    controller: controller
      ? {
          trigger: clamp(controller.trigger, 0, 1),
          grip: clamp(controller.grip, 0, 1),
          x: Boolean(controller.x),
          y: Boolean(controller.y),
          joystick: f32([clamp(controller.joystick[0], -1, 1), clamp(controller.joystick[1], -1, 1)]),
        }
      : null,
  };
  if (Number.isFinite(rttUs) && rttUs >= 0) msg.rtt_us = Math.round(rttUs);
  if (typeof camera === 'string') msg.camera = camera.slice(0, MAX_STR);
  return encode(msg);
}

/**
 * An `image` frame: t = exposure [ns, headset clock]; jpeg: Uint8Array of one baseline JPEG;
 * head: 7 numbers in track at exposure (or null). The page sends no `intrinsics` and no
 * `cam_in_head`: the browser's camera API exposes neither (docs/protocol.md).
 */
export function encodeImage(seq, t, { jpeg, head }) {
  const msg = { type: 'image', seq, t, jpeg };
  if (head) msg.head = f32(head);
  return encode(msg);
}

// --- decoding --------------------------------------------------------------------------------

/**
 * Decode a server frame (welcome, feedback, error) into a plain object; feedback's bin fields
 * become number arrays (q: 6 [rad], base and held: 7 numbers in track or null).
 */
export function decodeServer(data) {
  const msg = decode(new Uint8Array(data));
  if (!msg || typeof msg !== 'object' || typeof msg.type !== 'string') {
    throw new Error('server frame is not a map with a type');
  }
  if (msg.type === 'feedback') {
    const q = msg.q == null ? null : fromF32(msg.q);
    if (q && q.length !== 6) throw new Error(`feedback q has ${q.length} values, expected 6`);
    const base = msg.base == null ? null : fromF32(msg.base);
    if (base && base.length !== 7) throw new Error(`feedback base has ${base.length} values`);
    const held = msg.held == null ? null : fromF32(msg.held);
    if (held && held.length !== 7) throw new Error(`feedback held has ${held.length} values`);
    return { ...msg, q, base, held };
  }
  return msg;
}
