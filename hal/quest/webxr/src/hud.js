// Status panel drawn into the 3D scene (immersive-ar has no DOM overlay on Quest): a canvas
// texture on a small plane in front of the viewer with the feasibility state, IK solution k/n,
// a red recording dot, the link, the headset camera and any notices about what the browser did not grant.

import * as THREE from 'three';

const W = 768;
const H = 256;

const STATE_TEXT = {
  tracking: ['TRACKING', '#4cd964'],
  infeasible: ['INFEASIBLE', '#ff3b30'],
  awaiting_realign: ['MOVE HAND BACK TO THE ROBOT', '#ffcc00'],
  stale: ['LINK STALE', '#ff9500'],
};

export class Hud {
  constructor() {
    this.canvas = document.createElement('canvas');
    this.canvas.width = W;
    this.canvas.height = H;
    this.ctx = this.canvas.getContext('2d');
    this.texture = new THREE.CanvasTexture(this.canvas);
    this.texture.colorSpace = THREE.SRGBColorSpace;
    const material = new THREE.MeshBasicMaterial({
      map: this.texture,
      transparent: true,
      depthTest: false,
      depthWrite: false,
    });
    this.mesh = new THREE.Mesh(new THREE.PlaneGeometry(0.36, 0.12), material);
    this.mesh.name = 'hud';
    this.mesh.renderOrder = 10;
    this.mesh.position.set(0, -0.16, -0.6);
    this.state = {
      state: 'tracking',
      reason: null,
      solution: 0,
      nSolutions: 0,
      recording: 'idle',
      text: '',
      link: '',
      camera: '',
      notices: [],
      lines: [],
    };
    this._key = '';
    this.draw();
  }

  /** Update from a feedback message (protocol field names). */
  setFeedback(fb) {
    Object.assign(this.state, {
      state: fb.state ?? 'tracking',
      reason: fb.reason ?? null,
      solution: fb.solution ?? 0,
      nSolutions: fb.n_solutions ?? 0,
      recording: fb.recording ?? 'idle',
      text: fb.text ?? '',
    });
    this.draw();
  }

  setLink(text) {
    this.state.link = text;
    this.draw();
  }

  setCamera(text) {
    this.state.camera = text;
    this.draw();
  }

  setNotices(notices) {
    this.state.notices = notices;
    this.draw();
  }

  /** The lines the panel shows (also read by the browser test). */
  lines() {
    const s = this.state;
    const [label] = STATE_TEXT[s.state] || [String(s.state).toUpperCase()];
    const reason = s.reason ? ` (${s.reason.replaceAll('_', ' ')})` : '';
    const ik = s.nSolutions > 0 ? `IK ${s.solution}/${s.nSolutions}` : 'IK -/-';
    const rec = { idle: 'not recording', recording: 'REC', paused: 'REC paused' }[s.recording] ??
      String(s.recording);
    const out = [`${label}${reason}`, `${ik}   ${rec}`];
    if (s.text) out.push(s.text);
    if (s.link) out.push(s.link);
    if (s.camera) out.push(s.camera);
    return out.concat(s.notices);
  }

  draw() {
    const lines = this.lines();
    const key = JSON.stringify([lines, this.state.recording, this.state.state]);
    if (key === this._key) return;
    this._key = key;
    this.state.lines = lines;
    const ctx = this.ctx;
    ctx.clearRect(0, 0, W, H);
    ctx.fillStyle = 'rgba(10, 14, 20, 0.72)';
    roundRect(ctx, 4, 4, W - 8, H - 8, 24);
    ctx.fill();
    const [, colour] = STATE_TEXT[this.state.state] || ['', '#ffffff'];
    ctx.fillStyle = colour;
    ctx.font = 'bold 44px sans-serif';
    ctx.textBaseline = 'top';
    ctx.fillText(lines[0], 28, 22, W - 130);
    ctx.fillStyle = '#ffffff';
    ctx.font = '32px sans-serif';
    lines.slice(1, 6).forEach((line, i) => ctx.fillText(line, 28, 80 + 34 * i, W - 56));
    // Recording: a red dot; paused: a hollow red ring.
    if (this.state.recording === 'recording' || this.state.recording === 'paused') {
      ctx.beginPath();
      ctx.arc(W - 60, 48, 22, 0, 2 * Math.PI);
      if (this.state.recording === 'recording') {
        ctx.fillStyle = '#ff1a1a';
        ctx.fill();
      } else {
        ctx.lineWidth = 6;
        ctx.strokeStyle = '#ff1a1a';
        ctx.stroke();
      }
    }
    this.texture.needsUpdate = true;
  }
}

function roundRect(ctx, x, y, w, h, r) {
  ctx.beginPath();
  ctx.moveTo(x + r, y);
  ctx.arcTo(x + w, y, x + w, y + h, r);
  ctx.arcTo(x + w, y + h, x, y + h, r);
  ctx.arcTo(x, y + h, x, y, r);
  ctx.arcTo(x, y, x + w, y, r);
  ctx.closePath();
}
