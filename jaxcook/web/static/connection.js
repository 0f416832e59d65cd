// The websocket to the server: hello with the session token, then keys out and game messages in.
// A dropped connection is retried (with backoff) while the game may still be resumed; the server pauses or
// ends the game as it is configured, and a reconnect within its grace period resumes it. A final close
// (the server no longer knows the token or its game, e.g. after a restart; or it closed the connection on
// purpose) ends the retries, and onClose says why (`gone`: the game cannot be resumed).

const FINAL_CODES = new Set([1008, 4400, 4401, 4404, 4408, 4409]);
// the session or its game is gone (the server restarted, or the game ended meanwhile)
export const GONE_CODES = new Set([4401, 4404]);

export class GameConnection {
  constructor(token, { onMessage, onState, onClose } = {}) {
    this.token = token;
    this.onMessage = onMessage || (() => {});
    this.onState = onState || (() => {});
    this.onClose = onClose || (() => {});
    this.ws = null;
    this.finished = false;
    this.retries = 0;
    this.pingId = 0;
    this.pings = new Map();
    this.rttMs = null;
  }

  url() {
    const proto = location.protocol === "https:" ? "wss:" : "ws:";
    return `${proto}//${location.host}/ws`;
  }

  open() {
    const ws = new WebSocket(this.url());
    this.ws = ws;
    ws.onopen = () => {
      this.retries = 0;
      ws.send(JSON.stringify({ type: "hello", token: this.token }));
      this.ping();
    };
    ws.onmessage = (ev) => {
      let msg;
      try {
        msg = JSON.parse(ev.data);
      } catch {
        return;
      }
      if (msg.type === "pong") {
        const t0 = this.pings.get(msg.id);
        if (t0 !== undefined) this.rttMs = performance.now() - t0;
        this.pings.delete(msg.id);
        return;
      }
      if (msg.type === "over") this.finished = true;
      if (msg.type === "state") this.onState(msg);
      else this.onMessage(msg);
    };
    ws.onclose = (ev) => {
      if (this.ws !== ws) return;
      const final = this.finished || FINAL_CODES.has(ev.code);
      this.onClose({ code: ev.code, reason: ev.reason, final, gone: !this.finished && GONE_CODES.has(ev.code) });
      if (!final) {
        const delay = Math.min(5000, 250 * 2 ** this.retries++);
        setTimeout(() => { if (!this.finished) this.open(); }, delay);
      }
    };
  }

  sendKey(action, clientTime) {
    if (this.ws && this.ws.readyState === WebSocket.OPEN) {
      this.ws.send(JSON.stringify({ type: "key", action, t: Math.round(clientTime * 1000) / 1000 }));
    }
  }

  ping() {
    if (this.ws && this.ws.readyState === WebSocket.OPEN) {
      this.pingId += 1;
      this.pings.set(this.pingId, performance.now());
      this.ws.send(JSON.stringify({ type: "ping", id: this.pingId }));
    }
  }

  // for tests and for a "leave" button: drop the socket (the server's grace period decides what follows)
  drop() {
    if (this.ws) this.ws.close();
  }

  close() {
    this.finished = true;
    if (this.ws) this.ws.close();
  }
}

// POST /api/play: start a game with a partner from the menu (or "human": the lobby). A token the server no
// longer knows (it restarted) is dropped and the request made once more without it: a new session.
export async function requestGame(partner, layout, token = null) {
  const body = { partner };
  if (layout) body.layout = layout;
  if (token) body.token = token;
  const r = await fetch("/api/play", {
    method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(body),
  });
  let data = {};
  try { data = await r.json(); } catch { /* not JSON */ }
  if (r.status === 401 && token) return requestGame(partner, layout, null);
  if (!r.ok) throw new Error(data.error || `HTTP ${r.status}`);
  return data;
}
