// The overseer page with ?sortie=ID: the flight view's state, its lifecycle (the sortie,
// the link, the chart's history, the vehicle panel) and the decisions it sends. What the
// link brings is applied in overseer_messages.js, drawn in overseer_render.js; the pad
// and keys are overseer_pad.js.
import { NOOP, describeAction } from "./actions.js";
import { api, showError } from "./api.js";
import { StatsChart, movingRate } from "./chart.js";
import { FpvView } from "./fpv.js";
import { applyFrame, applyMessage } from "./overseer_messages.js";
import { bindKeys, buildPad } from "./overseer_pad.js";
import { bindQuery, queryKey, renderQuery } from "./overseer_query.js";
import {
  STATE_WORDS,
  controllerName,
  renderControls,
  renderFpvNote,
  renderProposal,
  renderTimers,
  renderTopbar,
} from "./overseer_render.js";
import { VehiclePanel } from "./vehicle_panel.js";
import { ReconnectingSocket, wsUrl } from "./ws.js";

const $ = (id) => document.getElementById(id);

/** One sortie's flight view; window.sparFlight in the page (the browser tests read it). */
export class FlightView {
  constructor(sortieId, user, consoleInfo) {
    this.id = sortieId;
    this.user = user;
    this.consoleInfo = consoleInfo;
    this.sortie = null;
    this.state = "ready";
    this.stateReason = "";
    this.mode = "gate";
    this.controller = null;
    this.link = "connecting";
    this.linkDetail = "";
    this.proposal = null; // the open step's proposal, null once decided
    this.sentFor = null; // t of the decision in flight
    this.composed = null; // [4] while an override is being composed
    this.keyed = new Set(); // branches the overseer set while composing
    this.countdown = null; // {t, endsAt, total} while the veto countdown runs
    this.stopSentFor = null; // t (or "next": no step shown) of the countdown stop in flight
    this.lateDecisionFor = null; // t of a decision refused because its step had flown
    this.checkpoints = new Map();
    this.ckptChange = null; // {from, to, t}: the last hot-swap, shown in the top bar for a while
    this.failsafe = null; // the last failsafe event until the sortie runs again
    // Newest frame received, and newest drawn, per kind: a frame older than one received
    // is dropped unread; once decoded it is drawn unless a newer one was drawn meanwhile.
    this.lastRgbT = -1;
    this.lastMaskT = -1;
    this.shownRgbT = -1;
    this.shownMaskT = -1;
    this.stepTimes = [];
    this.fpv = new FpvView($("fpv"));
    this.chart = new StatsChart($("chart"));
    this.socket = null;
    this.vehicle = null; // VehiclePanel on a MAVLink vehicle
    this.lastStep = null; // the last executed step's message
    this.youControlFlag = false; // hello's you_control, for a controller the server leaves unnamed
    this.padButtons = []; // the pad's buttons, one row per branch
    this.shownWhy = ""; // the shown reason deciding is off, cleared with it
    this.query = null; // the open query (DEMONSTRATE, proposal hidden), overseer_query.js
    this.labels = null; // the planner's counts: labels_used / label_budget
  }

  async open() {
    $("flight").hidden = false;
    $("estop").hidden = false;
    for (const id of ["f-vehicle", "f-mode", "f-state", "f-ckpt", "f-link", "f-hz"]) $(id).hidden = false;
    this.padButtons = buildPad($("pad"), (b, c) => this.compose(b, c, false));
    this.bindControls();
    this.bindKeys();
    bindQuery(this);
    this.showMap();
    try {
      this.sortie = await api(`/api/sorties/${this.id}`);
    } catch (err) {
      showError(err, `sortie ${this.id}`);
      $("f-sortie").textContent = `sortie ${this.id} · not available`;
      this.link = "refused";
      this.linkDetail = err.detail ?? err.message;
      this.render();
      return;
    }
    this.applySortie(this.sortie);
    if (this.sortie.vehicle && this.sortie.vehicle !== "sim") {
      this.vehicle = new VehiclePanel(this.id, {
        canCommand: () => this.user.role === "admin" || this.youControl(),
        say: (text, warn) => this.say(text, warn),
        onChange: () => this.render(),
      });
      this.vehicle.open();
    }
    this.render();
    // The link first: deciding must not wait for the chart's history.
    this.socket = new ReconnectingSocket(wsUrl(`/api/sorties/${this.id}/ws`), {
      onJson: (m) => applyMessage(this, m),
      onFrame: (f) => applyFrame(this, f),
      onStatus: (status, detail) => this.onLink(status, detail),
    }).start();
    setInterval(() => renderTimers(this), 200);
    await Promise.all([this.loadCheckpoints(), this.loadHistory()]);
    this.render();
  }

  // ---- data in

  applySortie(s) {
    this.sortie = s;
    this.state = s.state;
    this.mode = s.mode;
    this.controller = s.controller;
    this.stateReason = s.end_reason ?? s.stop_reason ?? "";
    this.labels = s.labels ?? this.labels;
  }

  async loadCheckpoints() {
    try {
      const list = await api("/api/checkpoints");
      for (const c of list) this.checkpoints.set(c.id, c);
    } catch (err) {
      if (err.status !== 403) showError(err, "checkpoints");
    }
  }

  /** The chart's history so far (the live link only brings new steps). */
  async loadHistory() {
    const flags = [];
    const rewards = [];
    const ts = [];
    try {
      for (let offset = 0; ; offset += 100) {
        const page = await api(`/api/sorties/${this.id}/steps`, { query: { offset, limit: 100 } });
        for (const step of page.items) {
          ts.push(step.t);
          flags.push(step.intervened);
          rewards.push((rewards[rewards.length - 1] ?? 0) + (step.true_reward ?? 0));
        }
        if (page.items.length === 0 || offset + page.items.length >= page.total) break;
      }
    } catch (err) {
      showError(err, "step history");
      return;
    }
    const rates = movingRate(flags);
    this.chart.prepend(ts.map((t, i) => ({ t, rate: rates[i], reward: rewards[i] })));
  }

  onLink(status, detail) {
    this.link = status;
    this.linkDetail = detail;
    if (status !== "open") this.stopCountdownLocally();
    this.render();
  }

  // ---- decisions out

  /** The server names the controller; hello's you_control covers an unnamed one. */
  youControl() {
    const c = this.controller;
    if (c === null || c === undefined) return false;
    if (typeof c === "object") return c.username === this.user.username || c.id === this.user.id;
    if (typeof c === "number") return c === this.user.id;
    return c === this.user.username || (this.youControlFlag === true && c === "");
  }

  /** Why a decision cannot be sent now, or "" when it can. */
  whyNoDecision() {
    if (this.link !== "open") return "link lost: decisions are disabled";
    if (!this.youControl()) return this.controller ? `watching: ${controllerName(this.controller)} controls this sortie` : "take control to decide";
    if (this.state === "ended") return "the sortie has ended";
    if (this.state === "estop") return "e-stopped: resume to continue";
    if (this.state === "paused") return "paused: resume to continue";
    if (!this.proposal) return "no open step";
    if (this.sentFor === this.proposal.t) return "decision sent, waiting for the server";
    return "";
  }

  decide(action) {
    const why = this.whyNoDecision();
    if (why) {
      this.say(why, true);
      return;
    }
    const { t } = this.proposal;
    if (!this.socket.send({ type: "decide", t, action })) {
      this.say("link lost: not sent", true);
      return;
    }
    this.sentFor = t;
    this.lateDecisionFor = null;
    this.countdown = null;
    this.say(action === null ? `approving t=${t}…` : `overriding t=${t} with ${describeAction(action)}…`);
    this.render();
  }

  approve() {
    this.decide(null);
  }

  sendOverride() {
    if (!this.composed) {
      this.say("compose an override first (w/s a/d i/k j/l or the pad), then Enter", true);
      return;
    }
    this.decide(this.composed.slice());
  }

  /** Keys toggle a branch (same key again = back to hold); the pad's buttons set it. */
  compose(branch, choice, toggle) {
    if (!this.composed) {
      this.composed = NOOP.slice();
      this.keyed.clear();
    }
    this.composed[branch] = toggle && this.composed[branch] === choice ? 1 : choice;
    this.keyed.add(branch); // branches never touched hold by default (drawn dashed)
    this.render();
  }

  clearComposed() {
    this.composed = null;
    this.render();
  }

  /** Veto mode: any key or pad touch stops the countdown (the step then waits like gate
   * mode). Sent whenever a countdown may run, not only while this page shows one: the page
   * lags the server, and the server stops whichever step is open when the stop arrives (or
   * the next one), then says which (countdown_stopped). */
  stopCountdown() {
    if (this.mode !== "veto" || this.link !== "open" || !this.youControl()) return;
    if (!["running", "holding"].includes(this.state)) return;
    const p = this.proposal;
    const shown = p ? p.t : "next";
    if (p && (p.countdown_stopped || this.sentFor === p.t)) return; // it waits already
    if (this.stopSentFor === shown) return;
    const message = p ? { type: "countdown_stop", t: p.t } : { type: "countdown_stop" };
    if (!this.socket?.send(message)) return;
    this.stopSentFor = shown;
    this.countdown = null;
    this.say(p ? `stopping the countdown (you see t=${p.t})…` : "stopping the countdown…");
    this.render();
  }

  stopCountdownLocally() {
    this.countdown = null;
  }

  async estop() {
    // The WebSocket is the fast path; REST still works when the socket is down.
    if (this.socket?.send({ type: "estop" })) {
      this.say("E-STOP sent");
      return;
    }
    await this.command("estop");
  }

  async command(name) {
    try {
      const s = await api(`/api/sorties/${this.id}/${name}`, { method: "POST" });
      this.applySortie(s);
      this.say(`${name}: sortie is ${STATE_WORDS[s.state] ?? s.state}`);
    } catch (err) {
      showError(err, name);
    }
    this.render();
  }

  async control(name) {
    try {
      await api(`/api/sorties/${this.id}/control/${name}`, { method: "POST" });
      this.applySortie(await api(`/api/sorties/${this.id}`));
    } catch (err) {
      showError(err, `control ${name}`);
    }
    this.render();
  }

  // ---- input

  bindControls() {
    for (const name of ["start", "pause", "resume", "stop"]) $(`btn-${name}`).addEventListener("click", () => this.command(name));
    $("btn-take").addEventListener("click", () => this.control("take"));
    $("btn-release").addEventListener("click", () => this.control("release"));
    $("estop").addEventListener("click", () => this.estop());
    $("approve").addEventListener("click", (e) => {
      e.currentTarget.blur();
      this.approve();
    });
    $("send-override").addEventListener("click", (e) => {
      e.currentTarget.blur();
      this.sendOverride();
    });
    $("pad").addEventListener("pointerdown", () => this.stopCountdown());
  }

  bindKeys() {
    bindKeys({
      estop: () => this.estop(),
      query: (key) => queryKey(this, key),
      anyKey: () => this.stopCountdown(),
      approve: () => this.approve(),
      send: () => this.sendOverride(),
      clear: () => this.clearComposed(),
      toggleMask: () => {
        this.fpv.toggleMask(); // the FPV's own note says on / off
        renderFpvNote(this);
      },
      compose: (branch, choice) => this.compose(branch, choice, true),
    });
  }

  showMap() {
    const url = this.consoleInfo.map_url;
    if (!url) {
      $("map-note").textContent = "no 3-D map configured on this server";
      return;
    }
    const frame = $("map");
    frame.addEventListener("load", () => ($("map-note").hidden = true));
    frame.src = url;
  }

  say(text, warn = false) {
    const status = $("decide-status");
    status.textContent = text;
    status.dataset.timer = "";
    status.classList.toggle("warn", warn);
  }

  // ---- output

  render() {
    renderTopbar(this);
    renderProposal(this);
    renderControls(this);
    renderQuery(this);
  }
}
