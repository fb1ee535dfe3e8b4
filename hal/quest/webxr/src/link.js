// One connection of the headset link: hello/welcome handshake with the pairing token, then on
// the pose channel one sample per XR frame and feedback back, on the image channel one JPEG per
// camera frame sent (~10 Hz). Latest wins: when the socket still holds unsent data, the
// new sample is dropped instead of queued. A feedback marked `superseded` answers a sample the
// console never processed: it repeats the newest feedback, so it is counted but neither timed
// nor drawn again. Reconnects on its own unless the console refused the token or the protocol
// version.

import { decodeServer, encodeHello, encodeImage, encodeSample, WS_PATH } from './protocol.js';

// Close codes of hal/quest/protocol.py that retrying cannot fix.
const FATAL_CLOSE = {
  4001: 'the console refused the pairing token: open the URL the console shows now',
  4002: "the console speaks another protocol version: rebuild or reload the console's page",
};
// Unsent bytes above which a new message is dropped instead of queued: a few samples, or about
// one image (a Quest camera JPEG is 50-300 KiB).
const MAX_BUFFERED_BYTES = { pose: 8 * 1024, image: 256 * 1024 };

/** Headset clock: int nanoseconds since the page loaded (the XR frame time's time base). */
export function nowNs(ms = performance.now()) {
  return Math.round(ms * 1e6);
}

/** Default WebSocket URL: the page's own origin, protocol path. */
export function defaultWsUrl(loc = window.location) {
  return `${loc.protocol === 'https:' ? 'wss' : 'ws'}://${loc.host}${WS_PATH}`;
}

export class HeadsetLinkClient {
  /**
   * url: ws:// or wss:// URL; token: pairing token; channel: 'pose' or 'image';
   * onFeedback(msg), onStatus(status) callbacks.
   */
  constructor(url, token, { channel = 'pose', onFeedback = () => {}, onStatus = () => {} } = {}) {
    this.url = url;
    this.token = token;
    this.channel = channel;
    this.onFeedback = onFeedback;
    this.onStatus = onStatus;
    this.seq = 0;
    this.ws = null;
    this.stopped = false;
    this.retryMs = 250;
    this.lastRttUs = null;
    this.stats = {
      state: 'idle', // idle | connecting | handshake | ready | closed | refused
      detail: '',
      sent: 0,
      dropped: 0,
      feedback: 0,
      superseded: 0,
      errors: 0,
      lastError: null,
      session: null,
      staleMs: null,
      rttMs: null,
      connects: 0,
    };
  }

  get ready() {
    return this.stats.state === 'ready';
  }

  _status(state, detail = '') {
    this.stats.state = state;
    this.stats.detail = detail;
    this.onStatus(this.stats);
  }

  connect() {
    if (this.stopped) return;
    if (!this.token) {
      this._status('refused', 'no pairing token in the URL (?token=...)');
      return;
    }
    let ws;
    try {
      ws = new WebSocket(this.url);
    } catch (err) {
      this._status('refused', `bad WebSocket URL ${this.url}: ${err.message}`);
      return;
    }
    ws.binaryType = 'arraybuffer';
    this.ws = ws;
    this._status('connecting', this.url);
    ws.onopen = () => {
      this._status('handshake', 'sent hello');
      ws.send(encodeHello(this._nextSeq(), nowNs(), this.token, this.channel));
    };
    ws.onmessage = (ev) => this._onMessage(ev.data);
    ws.onclose = (ev) => {
      if (this.ws !== ws) return;
      this.ws = null;
      const fatal = FATAL_CLOSE[ev.code];
      if (fatal || this.stopped) {
        this._status(this.stopped ? 'closed' : 'refused', fatal || 'closed');
        return;
      }
      const why = ev.reason ? `${ev.code} ${ev.reason}` : `${ev.code}`;
      this._status('closed', `connection closed (${why}); retrying in ${this.retryMs} ms`);
      setTimeout(() => this.connect(), this.retryMs);
      this.retryMs = Math.min(this.retryMs * 2, 4000);
    };
  }

  close() {
    this.stopped = true;
    if (this.ws) this.ws.close(1000, 'page closed');
  }

  _nextSeq() {
    this.seq += 1;
    return this.seq;
  }

  _onMessage(data) {
    let msg;
    try {
      msg = decodeServer(data);
    } catch (err) {
      this.stats.errors += 1;
      this.stats.lastError = `undecodable server frame: ${err.message}`;
      return;
    }
    if (msg.type === 'welcome') {
      this.stats.session = msg.session ?? null;
      this.stats.staleMs = msg.stale_ms ?? null;
      this.stats.connects += 1;
      this.retryMs = 250;
      this._status('ready', `session ${msg.session ?? '?'}`);
    } else if (msg.type === 'feedback' && msg.superseded === true) {
      this.stats.superseded += 1;
    } else if (msg.type === 'feedback') {
      this.stats.feedback += 1;
      if (Number.isFinite(msg.echo_t)) {
        const rttNs = nowNs() - msg.echo_t;
        if (rttNs >= 0) {
          this.lastRttUs = rttNs / 1e3;
          this.stats.rttMs = rttNs / 1e6;
        }
      }
      this.onFeedback(msg);
    } else if (msg.type === 'error') {
      this.stats.errors += 1;
      this.stats.lastError = `${msg.code}: ${msg.message}`;
      this.onStatus(this.stats);
    }
  }

  /** Send one frame made by encode(seq); returns false when dropped (not ready or backlog). */
  _send(encode) {
    const ws = this.ws;
    if (!ws || !this.ready || ws.readyState !== WebSocket.OPEN) return false;
    if (ws.bufferedAmount > MAX_BUFFERED_BYTES[this.channel]) {
      this.stats.dropped += 1;
      return false;
    }
    ws.send(encode(this._nextSeq()));
    this.stats.sent += 1;
    return true;
  }

  /** Send one sample (see encodeSample) on the pose channel. */
  sendSample(tNs, sample) {
    return this._send((seq) => encodeSample(seq, tNs, { ...sample, rttUs: this.lastRttUs }));
  }

  /** Send one image (see encodeImage) on the image channel; tNs = exposure time. */
  sendImage(tNs, image) {
    return this._send((seq) => encodeImage(seq, tNs, image));
  }
}
