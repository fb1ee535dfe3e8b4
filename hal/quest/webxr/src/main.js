// ARMimic headset client. Opened in the Quest browser from the URL the console shows:
//   http://localhost:PORT/?token=TOKEN[&ws=ws://localhost:PORT/ws][&preview=1]
// Enters immersive-ar with hand tracking, streams head + right hand + left controller to the
// console (protocol v1, docs/protocol.md) every XR frame, sends egocentric JPEGs from the
// headset's passthrough camera at ~10 Hz on the image channel (camera.js; &camera=off: none),
// and draws the virtual UR3e at the configuration of each feedback message. Without XR (or with
// ?preview=1) it renders the same robot view on a normal page.

import * as THREE from 'three';
import { HeadCamera, PoseHistory } from './camera.js';
import { Hud } from './hud.js';
import { findSources, readController, readHand, readHead } from './input.js';
import { HeadsetLinkClient, defaultWsUrl, nowNs } from './link.js';
import { WEBXR_FROM_TRACK } from './protocol.js';
import { RobotView } from './robot.js';

const params = new URLSearchParams(window.location.search);
const token = params.get('token') || '';
const wsUrl = params.get('ws') || defaultWsUrl();
const forcePreview = params.get('preview') === '1';
const cameraOff = params.get('camera') === 'off';

const ui = {
  status: document.getElementById('status'),
  notices: document.getElementById('notices'),
  enter: document.getElementById('enter-xr'),
  mode: document.getElementById('mode'),
  camera: document.getElementById('camera'),
  cameraText: document.getElementById('camera-text'),
};

// Everything the page knows, readable from devtools (and by the browser test).
const app = {
  ready: false,
  error: null,
  mode: 'starting', // starting | preview | xr
  xr: { supported: null, sessionMode: null, features: null, refSpace: null, frames: 0 },
  sources: { hand: false, controller: false, handSeenIn: null, controllerSeenIn: null },
  notices: [],
  samples: { sent: 0, lastSent: null },
  feedback: { received: 0, last: null },
  robot: null,
  hud: null,
  link: null,
  camera: null, // HeadCamera.state: status, reason, frames taken, sent, skipped
  imageLink: null, // stats of the image-channel connection
  base: { fromConsole: false, matrixTrack: null },
  recordingDot: 'none', // 'filled' while recording, 'hollow' while paused (docs/protocol.md)
  held: null, // while awaiting_realign: the TCP position the robot holds, in the scene
};
window.armimic = app;

function showError(message) {
  app.error = message;
  ui.status.textContent = message;
  ui.status.classList.add('error');
}

async function loadModel() {
  const res = await fetch('/model.json', { cache: 'no-store' });
  if (!res.ok) throw new Error(`GET /model.json: HTTP ${res.status}`);
  return res.json();
}

// --- scene -------------------------------------------------------------------------------------

function buildScene(model) {
  const renderer = new THREE.WebGLRenderer({ antialias: true, alpha: true });
  renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
  renderer.setSize(window.innerWidth, window.innerHeight);
  renderer.setClearColor(0x000000, 0);
  renderer.xr.enabled = true;
  document.getElementById('view').appendChild(renderer.domElement);

  const scene = new THREE.Scene();
  const camera = new THREE.PerspectiveCamera(60, window.innerWidth / window.innerHeight, 0.02, 20);
  scene.add(camera);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x445566, 1.6));
  const sun = new THREE.DirectionalLight(0xffffff, 1.8);
  sun.position.set(1, 3, 2);
  scene.add(sun);

  // base (z up) -> track -> WebXR scene.
  const robotRoot = new THREE.Group();
  robotRoot.name = 'robot-root';
  robotRoot.matrixAutoUpdate = false;
  scene.add(robotRoot);
  const robot = new RobotView(model);
  robotRoot.add(robot.group);

  const hud = new Hud();
  camera.add(hud.mesh);

  // Where the hand has to return while the console awaits realignment: a yellow ring + axes.
  const heldMarker = new THREE.Group();
  heldMarker.name = 'held-tcp';
  heldMarker.matrixAutoUpdate = false;
  heldMarker.visible = false;
  heldMarker.add(
    new THREE.Mesh(
      new THREE.TorusGeometry(0.035, 0.004, 8, 32),
      new THREE.MeshBasicMaterial({ color: 0xffcc00, transparent: true, opacity: 0.9 }),
    ),
    new THREE.AxesHelper(0.05),
  );
  scene.add(heldMarker);

  window.addEventListener('resize', () => {
    if (renderer.xr.isPresenting) return;
    camera.aspect = window.innerWidth / window.innerHeight;
    camera.updateProjectionMatrix();
    renderer.setSize(window.innerWidth, window.innerHeight);
  });
  return { renderer, scene, camera, robotRoot, robot, hud, heldMarker };
}

const webxrFromTrack = new THREE.Matrix4().fromArray(WEBXR_FROM_TRACK);

/** Place the robot base: T_track_base from 7 numbers (track frame) -> scene matrix. */
function placeBase(robotRoot, pose7) {
  const [px, py, pz, qx, qy, qz, qw] = pose7;
  const T = new THREE.Matrix4().compose(
    new THREE.Vector3(px, py, pz),
    new THREE.Quaternion(qx, qy, qz, qw).normalize(),
    new THREE.Vector3(1, 1, 1),
  );
  robotRoot.matrix.multiplyMatrices(webxrFromTrack, T);
  robotRoot.matrixWorldNeedsUpdate = true;
  app.base.matrixTrack = T.toArray();
}

/** Before the console sends a base pose: 0.45 m ahead of the head, 0.35 m below, facing it. */
function provisionalBase(robotRoot, head7) {
  const [hx, hy, hz, qx, qy, qz, qw] = head7;
  const fwd = new THREE.Vector3(1, 0, 0).applyQuaternion(new THREE.Quaternion(qx, qy, qz, qw));
  const yaw = Math.atan2(fwd.y, fwd.x);
  const x = hx + 0.45 * Math.cos(yaw);
  const y = hy + 0.45 * Math.sin(yaw);
  // Robot base facing the operator (rotated pi about z), upright.
  const half = (yaw + Math.PI) / 2;
  placeBase(robotRoot, [x, y, hz - 0.35, 0, 0, Math.sin(half), Math.cos(half)]);
}

// --- feedback ----------------------------------------------------------------------------------

function applyFeedback(ctx, fb) {
  const { robot, robotRoot, hud } = ctx;
  app.feedback.received += 1;
  app.feedback.last = {
    q: fb.q,
    state: fb.state,
    reason: fb.reason ?? null,
    solution: fb.solution ?? 0,
    n_solutions: fb.n_solutions ?? 0,
    recording: fb.recording ?? 'idle',
    held: fb.held ?? null,
    gripper: fb.gripper ?? null,
    text: fb.text ?? null,
    echo_seq: fb.echo_seq ?? null,
  };
  if (fb.base) {
    placeBase(robotRoot, fb.base);
    app.base.fromConsole = true;
  }
  robotRoot.updateMatrixWorld(true);
  if (fb.q) robot.setQ(fb.q);
  else if (fb.base) robot.setQ(robot.state.q);
  if (Number.isFinite(fb.gripper)) robot.setGripper(fb.gripper);
  // Red whenever the console is not tracking the hand (infeasible, awaiting realign, stale).
  robot.setInfeasible(fb.state !== 'tracking');
  showHeld(ctx, fb.state === 'awaiting_realign' ? fb.held : null);
  hud.setFeedback(fb);
  app.recordingDot = { recording: 'filled', paused: 'hollow' }[fb.recording] ?? 'none';
}

/** While awaiting realignment: a marker where the hand must come back to (pose7 in track). */
function showHeld(ctx, pose7) {
  const marker = ctx.heldMarker;
  if (!pose7) {
    marker.visible = false;
    app.held = null;
    return;
  }
  const [px, py, pz, qx, qy, qz, qw] = pose7;
  const T = new THREE.Matrix4().compose(
    new THREE.Vector3(px, py, pz),
    new THREE.Quaternion(qx, qy, qz, qw).normalize(),
    new THREE.Vector3(1, 1, 1),
  );
  marker.matrix.multiplyMatrices(webxrFromTrack, T);
  marker.matrixWorldNeedsUpdate = true;
  marker.visible = true;
  const p = new THREE.Vector3().setFromMatrixPosition(marker.matrix);
  app.held = [p.x, p.y, p.z];
}

// --- notices -----------------------------------------------------------------------------------

function setNotices(ctx, notices) {
  if (JSON.stringify(notices) === JSON.stringify(app.notices)) return;
  app.notices = notices;
  ctx.hud.setNotices(notices);
  ui.notices.replaceChildren(
    ...notices.map((n) => {
      const li = document.createElement('li');
      li.textContent = n;
      return li;
    }),
  );
}

function linkText(stats) {
  const rtt = stats.rttMs == null ? '' : `, rtt ${stats.rttMs.toFixed(1)} ms`;
  const map = {
    idle: 'console: not connected',
    connecting: 'console: connecting',
    handshake: 'console: pairing',
    ready: `console: connected${rtt}`,
    closed: 'console: reconnecting',
    refused: `console: ${stats.detail}`,
  };
  return map[stats.state] ?? stats.state;
}

// --- XR ------------------------------------------------------------------------------------------

const OPTIONAL_FEATURES = ['local-floor', 'hand-tracking', 'tracked-sources'];

async function pickSessionMode() {
  if (!navigator.xr) return null;
  for (const mode of ['immersive-ar', 'immersive-vr']) {
    try {
      if (await navigator.xr.isSessionSupported(mode)) return mode;
    } catch {
      // try the next mode
    }
  }
  return null;
}

function sessionNotices(granted, sessionMode) {
  const out = [];
  if (sessionMode !== 'immersive-ar') {
    out.push('No passthrough (immersive-ar not offered): running in immersive-vr.');
  }
  if (granted && !granted.includes('local-floor')) {
    out.push('local-floor not granted: heights are relative to where the session started.');
  }
  if (granted && !granted.includes('hand-tracking')) {
    out.push('Hand tracking NOT granted: enable hand tracking in the Quest settings and re-enter.');
  }
  if (granted && !granted.includes('tracked-sources')) {
    out.push('tracked-sources not granted: hand + controller only from inputSources.');
  }
  return out;
}

function frameNotices(base, found) {
  const out = [...base];
  if (!found.hand) out.push('Right hand not seen: hold it up, controller out of it.');
  if (!found.controller) out.push('Left controller not seen: pick it up (Y starts, X ends).');
  return out;
}

async function enterXR(ctx, sessionMode) {
  const { renderer } = ctx;
  let session;
  try {
    session = await navigator.xr.requestSession(sessionMode, {
      optionalFeatures: OPTIONAL_FEATURES,
    });
  } catch (err) {
    showError(`Could not start ${sessionMode}: ${err.message}`);
    return;
  }
  const granted = Array.isArray(session.enabledFeatures) ? [...session.enabledFeatures] : null;
  const refType = !granted || granted.includes('local-floor') ? 'local-floor' : 'local';
  renderer.xr.setReferenceSpaceType(refType);
  try {
    await renderer.xr.setSession(session);
  } catch (err) {
    if (refType === 'local') throw err;
    renderer.xr.setReferenceSpaceType('local');
    await renderer.xr.setSession(session);
  }
  app.mode = 'xr';
  app.xr.sessionMode = sessionMode;
  app.xr.features = granted;
  app.xr.refSpace = renderer.xr.getReferenceSpace() ? refType : null;
  app.xr.sessionNotices = sessionNotices(granted, sessionMode);
  ui.mode.textContent = `${sessionMode}${granted ? `: ${granted.join(', ')}` : ''}`;
  ctx.needsBase = true;
  ctx.hud.mesh.position.set(0, -0.16, -0.6);
  session.addEventListener('end', () => {
    previewCamera(ctx);
    app.mode = 'preview';
    app.xr.sessionMode = null;
    ui.enter.disabled = false;
  });
}

/** One XR frame: read inputs, send the sample. */
function xrFrame(ctx, time, frame) {
  const refSpace = ctx.renderer.xr.getReferenceSpace();
  if (!refSpace) return;
  app.xr.frames += 1;
  const head = readHead(frame, refSpace);
  const found = findSources(frame.session);
  app.sources.hand = Boolean(found.hand);
  app.sources.controller = Boolean(found.controller);
  app.sources.handSeenIn = found.handIn;
  app.sources.controllerSeenIn = found.controllerIn;
  setNotices(ctx, frameNotices(app.xr.sessionNotices || [], found));
  if (!head) return;
  ctx.poses.push(time, head);
  if (ctx.needsBase && !app.base.fromConsole) {
    provisionalBase(ctx.robotRoot, head);
    ctx.needsBase = false;
  }
  const hand = readHand(frame, refSpace, found.hand ? found.hand.hand : null);
  const controller = readController(found.controller);
  const sample = {
    head,
    wrist: hand ? hand.wrist : null,
    joints: hand ? hand.joints : null,
    confidence: hand ? hand.confidence : 0,
    controller,
    camera: ctx.headCamera.protocolStatus,
  };
  const tNs = nowNs(time);
  if (ctx.link && ctx.link.sendSample(tNs, sample)) {
    app.samples.sent += 1;
    app.samples.lastSent = { t: tNs, ...sample };
  }
}

/** The non-XR view: robot base at the origin seen from its side, HUD at the bottom. */
function previewCamera(ctx) {
  // Scene coordinates are WebXR's (y up): track (x, y, z) is scene (-y, z, -x).
  ctx.camera.position.set(0.95, 0.6, -0.45);
  ctx.camera.lookAt(0, 0.24, 0.12);
  ctx.camera.updateMatrixWorld(true);
  ctx.hud.mesh.position.set(0, -0.25, -0.6);
}

// --- headset camera ---------------------------------------------------------------------------

function startCamera(ctx, sessionMode) {
  ctx.poses = new PoseHistory();
  ctx.headCamera = new HeadCamera({
    poses: ctx.poses,
    container: ui.camera,
    onImage: ({ tMs, jpeg, head }) => Boolean(ctx.imageLink?.sendImage(nowNs(tMs), { jpeg, head })),
    onStatus: () => cameraStatus(ctx),
  });
  app.camera = ctx.headCamera.state;
  if (!token) ctx.headCamera.off('no pairing token in the URL');
  else if (cameraOff) ctx.headCamera.off('turned off in the page URL (camera=off)');
  else if (!sessionMode) ctx.headCamera.off('no XR session here, so no head pose to stamp images');
  else ctx.headCamera.start().catch((err) => ctx.headCamera.off(`camera failed: ${err.message}`));
}

/** Show the camera's state; open the image connection once frames can flow. */
function cameraStatus(ctx) {
  const text = ctx.headCamera.text;
  ctx.hud.setCamera(text);
  ui.cameraText.textContent = text;
  ui.camera.classList.toggle('off', ctx.headCamera.state.status === 'off');
  if (ctx.headCamera.state.status === 'on' && !ctx.imageLink) {
    ctx.imageLink = new HeadsetLinkClient(wsUrl, token, { channel: 'image' });
    app.imageLink = ctx.imageLink.stats;
    ctx.imageLink.connect();
  }
}

// --- start ---------------------------------------------------------------------------------------

async function main() {
  let model;
  try {
    model = await loadModel();
  } catch (err) {
    showError(`Cannot load the robot model from the console: ${err.message}`);
    return;
  }
  let ctx;
  try {
    ctx = buildScene(model);
  } catch (err) {
    showError(`Cannot draw the robot: ${err.message}`);
    return;
  }
  app.robot = ctx.robot.state;
  app.hud = ctx.hud.state;

  // Preview: base at the track origin, camera looking at it from the front-right.
  placeBase(ctx.robotRoot, [0, 0, 0, 0, 0, 0, 1]);
  previewCamera(ctx);
  const grid = new THREE.GridHelper(1.2, 12, 0x667788, 0x334455);
  ctx.scene.add(grid);
  ctx.grid = grid;

  if (token) {
    ctx.link = new HeadsetLinkClient(wsUrl, token, {
      onFeedback: (fb) => applyFeedback(ctx, fb),
      onStatus: (stats) => {
        const text = linkText(stats);
        ctx.hud.setLink(text);
        ui.status.textContent = text + (stats.lastError ? ` (last error: ${stats.lastError})` : '');
      },
    });
    app.link = ctx.link.stats;
    ctx.link.connect();
  } else {
    ctx.hud.setLink('console: no pairing token in the URL');
    ui.status.textContent = 'No pairing token: open the URL the console shows (…/?token=…).';
  }

  const sessionMode = forcePreview ? null : await pickSessionMode();
  app.xr.supported = Boolean(sessionMode);
  // Asked before Enter AR, so the permission prompt appears on the 2D page.
  startCamera(ctx, sessionMode);
  if (sessionMode) {
    ui.enter.hidden = false;
    ui.enter.textContent = sessionMode === 'immersive-ar' ? 'Enter AR' : 'Enter VR';
    ui.enter.addEventListener('click', () => {
      ui.enter.disabled = true;
      enterXR(ctx, sessionMode).catch((err) => showError(`XR failed: ${err.message}`));
    });
    ui.mode.textContent = `${sessionMode} available`;
  } else {
    ui.mode.textContent = forcePreview ? 'preview (?preview=1)' : 'preview: this browser has no WebXR';
  }
  app.mode = 'preview';
  app.applyFeedback = (fb) => applyFeedback(ctx, fb);

  ctx.renderer.setAnimationLoop((time, frame) => {
    const inXR = Boolean(frame);
    ctx.grid.visible = !inXR;
    if (inXR) xrFrame(ctx, time, frame);
    ctx.renderer.render(ctx.scene, ctx.camera);
  });
  app.ready = true;
}

main().catch((err) => showError(`Unexpected error: ${err.message}`));
