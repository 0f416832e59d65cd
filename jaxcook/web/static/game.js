// One game on the page: the websocket, the kitchen canvas, the HUD and the overlay. The play page (flow.js)
// and the study page (study.js) both use it; the elements are found by id (kitchen, status, overlay, ...).
// `view` is the object the page exposes as window.jaxcook (tests and simulated participants read it).

import { GameConnection } from "./connection.js";
import { KitchenRenderer } from "./draw.js";

const $ = (id) => document.getElementById(id);
const SEAT_NAMES = ["blue chef", "green chef"];

const STATUS_TEXT = {
  menu: "choose a partner",
  waiting: "waiting",
  countdown: "get ready",
  playing: "playing",
  paused: "paused",
  reconnecting: "reconnecting",
  over: "game over",
  aborted: "game over",
};

export function newView(extra = {}) {
  return {
    status: "menu", game: null, seat: null, step: 0, score: 0, state: null, welcome: null, over: null,
    statesReceived: 0, keysSent: 0, error: null, connection: null, ...extra,
  };
}

export class GameView {
  // palette: GET /api/palette; onOver(msg) after the overlay shows the result; onGone({code, reason}) when the
  // server no longer has the game (after a restart: the page moves on by itself); statusText: page overrides
  constructor(view, palette, { onOver = () => {}, onGone = () => {}, statusText = {}, showReplay = true } = {}) {
    this.view = view;
    this.palette = palette;
    this.onOverHook = onOver;
    this.onGoneHook = onGone;
    this.statusText = { ...STATUS_TEXT, ...statusText };
    this.showReplay = showReplay;
    this.renderer = null;
    this.countdownTimer = null;
    this.drawPending = false;
  }

  setStatus(status, title = "", text = "") {
    this.view.status = status;
    $("status").dataset.status = status;
    $("status").textContent = this.statusText[status] || status;
    const overlay = $("overlay");
    if (status === "playing") {
      overlay.hidden = true;
    } else {
      overlay.hidden = false;
      $("overlay-title").textContent = title;
      $("overlay-text").textContent = text;
    }
    const actions = $("overlay-actions");
    if (actions) actions.hidden = !(status === "over" || status === "aborted");
  }

  showStatus(msg) {
    clearInterval(this.countdownTimer);
    const w = this.view.welcome;
    const human = w && w.seats.every((s) => s.kind === "human");
    if (msg.status === "waiting") {
      this.setStatus("waiting", human ? "Waiting for another player" : "Waiting",
        human ? "Your game starts as soon as a second player joins." : "Connecting to your partner...");
    } else if (msg.status === "countdown") {
      const end = performance.now() + 1000 * (msg.seconds || 0);
      const tick = () => {
        const left = Math.max(0, (end - performance.now()) / 1000);
        this.setStatus("countdown", msg.queued ? "The kitchen is full" : `Get ready: ${Math.ceil(left)}`,
          msg.queued ? "Your game starts as soon as a place is free." : "Arrow keys / WASD to move, space to interact.");
      };
      tick();
      this.countdownTimer = setInterval(tick, 100);
    } else if (msg.status === "playing") {
      this.setStatus("playing");
      $("kitchen").focus();
    } else if (msg.status === "paused") {
      this.setStatus("paused", "Paused", "A player lost their connection; waiting for them to come back" +
        (msg.grace !== undefined ? ` (up to ${Math.round(msg.grace)} s).` : "."));
    }
  }

  hud() {
    const w = this.view.welcome;
    if (!w) return;
    $("score").textContent = String(this.view.score);
    $("time").textContent = Math.max(0, (w.steps - this.view.step) / w.tick_hz).toFixed(1);
  }

  scheduleDraw() {
    if (this.drawPending) return;
    this.drawPending = true;
    requestAnimationFrame(() => {
      this.drawPending = false;
      if (this.renderer) this.renderer.draw(this.view.state, this.view.seat);
      this.hud();
    });
  }

  onWelcome(w) {
    const v = this.view;
    v.welcome = w;
    v.game = w.game;
    v.seat = w.seat;
    v.step = w.step;
    v.score = w.score;
    v.state = w.state;
    const tile = Math.max(48, Math.min(96, Math.floor((window.innerWidth - 60) / w.layout.grid[0].length)));
    this.renderer = new KitchenRenderer($("kitchen"), w.layout.grid, this.palette, w.cook_time, tile);
    $("you").textContent = SEAT_NAMES[w.seat];
    const other = w.seats[1 - w.seat];
    $("partner-name").textContent = other.kind === "human" ? "another person" : other.description || other.name;
    this.showStatus(w.status);
    this.scheduleDraw();
  }

  onOver(msg) {
    clearInterval(this.countdownTimer);
    const v = this.view;
    v.over = msg;
    v.score = msg.score;
    const soups = Math.round(msg.score / 20);
    const title = msg.status === "over" ? `Game over: ${msg.score} points` : "Game ended";
    const text = msg.status === "over" ? `${soups} soup${soups === 1 ? "" : "s"} served.` : `(${msg.reason})`;
    this.setStatus(msg.status === "over" ? "over" : "aborted", title, text);
    const link = $("replay-link");
    if (link) {
      link.href = `/replay?game=${msg.game}`;
      link.hidden = !(msg.recorded && this.showReplay);
    }
    this.scheduleDraw();
    this.onOverHook(msg);
  }

  // open the game of a session token; returns the connection
  connect(token) {
    const v = this.view;
    if (v.connection) v.connection.close();
    v.over = null;
    v.state = null;
    const conn = new GameConnection(token, {
      onState: (msg) => {
        v.state = msg.state;
        v.step = msg.step;
        v.score = msg.score;
        v.statesReceived += 1;
        this.scheduleDraw();
      },
      onMessage: (msg) => {
        if (msg.type === "welcome") this.onWelcome(msg);
        else if (msg.type === "status") this.showStatus(msg);
        else if (msg.type === "over") this.onOver(msg);
        else if (msg.type === "error") v.error = msg;
      },
      onClose: ({ code, final, gone }) => {
        if (v.status === "over" || v.status === "aborted") return;
        if (!final) {
          this.setStatus("reconnecting", "Reconnecting", "The connection dropped.");
        } else if (gone) {  // e.g. the server restarted: this game cannot come back
          clearInterval(this.countdownTimer);
          v.connection = null;
          this.setStatus("aborted", "Game ended", "The server was restarted and this game could not be resumed.");
          this.onGoneHook({ code });
        } else {
          clearInterval(this.countdownTimer);
          this.setStatus("aborted", "Game ended", code === 4409 ? "This game was opened in another tab."
            : "The server closed the connection.");
        }
      },
    });
    v.connection = conn;
    conn.open();
    return conn;
  }

  sendKey(action, t) {
    const v = this.view;
    if (v.status !== "playing" || !v.connection) return;
    v.keysSent += 1;
    v.connection.sendKey(action, t);
  }
}
