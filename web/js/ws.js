// A WebSocket that comes back: reconnects with capped exponential backoff, notices a
// silent link (no message for STALE_MS despite pings) and treats it as lost, and never
// retries when the server refused us (close codes 4401 / 4403 / 4404: retrying would
// only hammer it). Binary messages are frames: [1 byte kind][4 bytes t BE][payload].

export const FRAME_RGB = 1; // JPEG 640x480
export const FRAME_MASK = 2; // PNG 128x128, grey 0/255

const PING_MS = 2000;
const STALE_MS = 6000; // three missed pongs: the link is gone even if TCP has not noticed
const BACKOFF_MIN_MS = 250;
const BACKOFF_MAX_MS = 5000;
const REFUSALS = {
  4401: "not logged in, or the token was revoked",
  4403: "your role may not open this sortie's link",
  4404: "no such sortie",
};

/** Split a binary frame message; null when it is too short to be one. */
export function parseFrame(buffer) {
  if (!(buffer instanceof ArrayBuffer) || buffer.byteLength < 5) return null;
  const view = new DataView(buffer);
  return { kind: view.getUint8(0), t: view.getUint32(1, false), payload: new Uint8Array(buffer, 5) };
}

/** The ws:// or wss:// URL of an API path on this page's own origin. */
export function wsUrl(path) {
  const scheme = location.protocol === "https:" ? "wss:" : "ws:";
  return `${scheme}//${location.host}${path}`;
}

export class ReconnectingSocket {
  /**
   * @param {string} url
   * @param {{onJson?: Function, onFrame?: Function, onStatus?: Function}} handlers
   *   onStatus(status, detail) with status in connecting | open | lost | refused | closed.
   */
  constructor(url, { onJson = () => {}, onFrame = () => {}, onStatus = () => {} } = {}) {
    this.url = url;
    this.onJson = onJson;
    this.onFrame = onFrame;
    this.onStatus = onStatus;
    this.socket = null;
    this.attempt = 0;
    this.stopped = false;
    this.lastHeard = 0;
    this.pingTimer = null;
    this.retryTimer = null;
    this.status = "closed";
  }

  start() {
    this.stopped = false;
    this.connect();
    return this;
  }

  /** Send a JSON message; false (and nothing sent) when the link is not open. */
  send(message) {
    if (!this.socket || this.socket.readyState !== WebSocket.OPEN) return false;
    this.socket.send(JSON.stringify(message));
    return true;
  }

  get isOpen() {
    return this.status === "open";
  }

  close() {
    this.stopped = true;
    clearTimeout(this.retryTimer);
    clearInterval(this.pingTimer);
    if (this.socket) this.socket.close(1000, "page closed");
    this.setStatus("closed");
  }

  setStatus(status, detail = "") {
    this.status = status;
    this.onStatus(status, detail);
  }

  connect() {
    clearTimeout(this.retryTimer);
    this.setStatus(this.attempt === 0 ? "connecting" : "lost", this.attempt === 0 ? "" : "reconnecting");
    let socket;
    try {
      socket = new WebSocket(this.url);
    } catch (err) {
      this.scheduleRetry(`cannot open: ${err.message}`);
      return;
    }
    socket.binaryType = "arraybuffer";
    this.socket = socket;
    socket.addEventListener("open", () => {
      this.attempt = 0;
      this.lastHeard = performance.now();
      this.setStatus("open");
      clearInterval(this.pingTimer);
      this.pingTimer = setInterval(() => this.heartbeat(), PING_MS);
    });
    socket.addEventListener("message", (event) => {
      this.lastHeard = performance.now();
      if (typeof event.data === "string") {
        let message;
        try {
          message = JSON.parse(event.data);
        } catch {
          return; // the server only sends JSON text; ignore anything else
        }
        if (message.type !== "pong") this.onJson(message);
        return;
      }
      const frame = parseFrame(event.data);
      if (frame) this.onFrame(frame);
    });
    socket.addEventListener("close", (event) => {
      if (socket !== this.socket) return; // an old socket we already gave up on
      clearInterval(this.pingTimer);
      if (this.stopped) return;
      const refusal = REFUSALS[event.code];
      if (refusal) {
        this.stopped = true;
        this.setStatus("refused", `${event.code}: ${event.reason || refusal}`);
        return;
      }
      this.scheduleRetry(event.reason || `closed (${event.code})`);
    });
  }

  heartbeat() {
    if (performance.now() - this.lastHeard > STALE_MS) {
      // Silent link: drop it and dial again rather than wait for TCP to notice.
      const stale = this.socket;
      this.socket = null;
      clearInterval(this.pingTimer);
      if (stale) stale.close(4000, "no answer to ping");
      this.scheduleRetry("no answer from the server");
      return;
    }
    this.send({ type: "ping" });
  }

  scheduleRetry(reason) {
    if (this.stopped) return;
    const delay = Math.min(BACKOFF_MAX_MS, BACKOFF_MIN_MS * 2 ** this.attempt);
    this.attempt += 1;
    const jittered = delay * (0.75 + Math.random() * 0.5);
    this.setStatus("lost", `${reason}; retrying in ${(jittered / 1000).toFixed(1)} s`);
    this.retryTimer = setTimeout(() => this.connect(), jittered);
  }
}
