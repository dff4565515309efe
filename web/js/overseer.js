// The overseer's page. Without ?sortie= it lists sorties and creates one; with
// ?sortie=ID it flies that sortie: live FPV + mask, the proposal per branch, the
// override pad (compose with keys, Enter sends), approve (space), e-stop (Escape),
// the veto countdown, stats chart, link state, and the 3-D map beside it; on a MAVLink
// vehicle also its telemetry and the take-off / land commands (vehicle_panel.js).
import { BRANCH_LABELS, CHOICE_NAMES, NOOP, OVERRIDE_KEYS, describeAction, keyFor, sameAction } from "./actions.js";
import { ApiError, api, el, formatTime, requireRole, showError, sortiePlace } from "./api.js";
import { StatsChart, movingRate } from "./chart.js";
import { FpvView, decodeImage } from "./fpv.js";
import { VehiclePanel } from "./vehicle_panel.js";
import { FRAME_MASK, FRAME_RGB, ReconnectingSocket, wsUrl } from "./ws.js";

const $ = (id) => document.getElementById(id);
const CKPT_NOTICE_STEPS = 20; // how long the top bar announces new weights

const STATE_WORDS = {
  ready: "READY",
  running: "RUNNING",
  paused: "PAUSED",
  holding: "HOLDING",
  estop: "E-STOP",
  ended: "ENDED",
};

// ---------------------------------------------------------------- sortie picker

async function showPicker(consoleInfo) {
  $("picker").hidden = false;
  $("f-sortie").textContent = "overseer · pick or create a sortie";
  fillSelect($("c-preset"), consoleInfo.presets ?? ["easy", "medium", "hard"], "medium");
  fillSelect($("c-mode"), consoleInfo.modes ?? ["gate", "veto", "auto"], "gate");
  $("refresh-list").addEventListener("click", loadSortieList);
  $("live-only").addEventListener("change", loadSortieList);
  $("create-form").addEventListener("submit", createSortie);
  await loadSortieList();
}

function fillSelect(select, values, preferred) {
  select.textContent = "";
  for (const value of values) select.append(el("option", { value, text: value, selected: value === preferred }));
}

async function loadSortieList() {
  const body = $("sortie-table").querySelector("tbody");
  try {
    const page = await api("/api/sorties", { query: { limit: 50, live: $("live-only").checked ? "true" : undefined } });
    body.textContent = "";
    for (const s of page.items) {
      const link = el("a", { href: `/overseer.html?sortie=${s.id}`, text: `sortie ${s.id}` });
      body.append(
        el("tr", {},
          el("td", {}, link),
          el("td", { text: STATE_WORDS[s.state] ?? s.state }),
          el("td", { text: s.mode }),
          el("td", { text: `${s.vehicle} ${sortiePlace(s)}` }),
          el("td", { class: "num", text: s.steps }),
          el("td", { class: "num", text: s.interventions }),
          el("td", { text: s.controller ?? "—" }),
          el("td", { text: formatTime(s.started_at) }),
        ),
      );
    }
    $("sortie-empty").hidden = page.items.length > 0;
  } catch (err) {
    showError(err, "list sorties");
  }
}

async function createSortie(event) {
  event.preventDefault();
  const form = event.currentTarget;
  const data = new FormData(form);
  const body = {
    preset: data.get("preset"),
    river_seed: Number(data.get("river_seed")),
    ic_seed: Number(data.get("ic_seed")),
    mode: data.get("mode"),
    veto_window_s: Number(data.get("veto_window_s")),
    decision_timeout_s: Number(data.get("decision_timeout_s")),
    step_hz: Number(data.get("step_hz")),
  };
  try {
    const sortie = await api("/api/sorties", { method: "POST", body });
    location.assign(`/overseer.html?sortie=${sortie.id}`);
  } catch (err) {
    showError(err, "create sortie");
  }
}

// ---------------------------------------------------------------- flight view

class FlightView {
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
    this.lastRgbT = -1;
    this.lastMaskT = -1;
    this.stepTimes = [];
    this.fpv = new FpvView($("fpv"));
    this.chart = new StatsChart($("chart"));
    this.socket = null;
    this.vehicle = null; // VehiclePanel on a MAVLink vehicle
  }

  async open() {
    $("flight").hidden = false;
    $("estop").hidden = false;
    for (const id of ["f-vehicle", "f-mode", "f-state", "f-ckpt", "f-link", "f-hz"]) $(id).hidden = false;
    this.buildPad();
    this.bindControls();
    this.bindKeys();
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
      onJson: (m) => this.onMessage(m),
      onFrame: (f) => this.onFrame(f),
      onStatus: (status, detail) => this.onLink(status, detail),
    }).start();
    setInterval(() => this.renderTimers(), 200);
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

  onMessage(m) {
    switch (m.type) {
      case "hello":
        this.applySortie(m.sortie);
        this.youControlFlag = Boolean(m.you_control);
        break;
      case "state":
        if (m.state === "running") this.failsafe = null;
        this.state = m.state;
        this.stateReason = m.reason ?? "";
        this.controller = m.controller ?? null;
        if (m.mode) this.mode = m.mode;
        if (m.state === "ended") this.proposal = null;
        break;
      case "proposal":
        this.onProposal(m);
        break;
      case "step":
        this.onStep(m);
        break;
      case "hold":
        // A hold also follows an e-stop or a pause; those states say more, keep them.
        if (!["estop", "paused", "ended"].includes(this.state)) {
          this.state = "holding";
          this.stateReason = m.reason ?? "hold";
          this.say(`vehicle holding (${this.stateReason}): the step stays open, approve or override to fly it`, true);
        }
        this.stopCountdownLocally();
        break;
      case "failsafe":
        // MAVLink vehicles: the vehicle's own safety response; the state message follows.
        this.failsafe = m;
        this.say(`FAILSAFE ${m.kind} at t=${m.t}: ${m.reason} — vehicle: ${m.response}`, true);
        break;
      case "telemetry": {
        // Four times a second: the panel, and the controls only when airborne flips.
        const was = this.vehicle?.airborne;
        this.vehicle?.update(m);
        if (this.vehicle && was !== this.vehicle.airborne) this.renderControls();
        return;
      }
      case "retrain":
        this.say(`retraining from the flown steps (job ${m.job_id}, after t=${m.t}); new weights arrive between two steps`);
        break;
      case "checkpoint":
        if (this.sortie) {
          this.ckptChange = { from: this.sortie.checkpoint_id, to: m.checkpoint_id, t: m.t };
          this.sortie.checkpoint_id = m.checkpoint_id;
        }
        this.loadCheckpoints().then(() => this.render());
        break;
      case "countdown_stopped":
        this.onCountdownStopped(m);
        break;
      case "decided":
        if (this.sentFor === m.t) this.sentFor = null;
        this.say(`t=${m.t} ${m.intervened ? "override" : "approval"} accepted: flew ${describeAction(m.executed)}`);
        if (this.proposal && this.proposal.t === m.t) this.proposal = null;
        break;
      case "error":
        if (m.t !== undefined && this.sentFor === m.t) this.sentFor = null;
        if (m.countdown_stopped) {
          // Veto mode: the decision came after its step flew. It was not applied; the step
          // open now waits instead, and countdown_stopped (next) offers it to decide.
          if (this.proposal && this.proposal.t === m.t) this.proposal = null;
          this.lateDecisionFor = m.t;
          const waiting = m.waiting_t === null || m.waiting_t === undefined ? "the next step" : `t=${m.waiting_t}`;
          this.say(`t=${m.t} flew before your decision arrived: not applied; ${waiting} waits for you`, true);
          break;
        }
        showError(new ApiError(m.code, m.detail, "ws"), m.t !== undefined ? `step ${m.t}` : "link");
        this.say(`refused (${m.code}): ${m.detail}`, true);
        break;
      default:
        break;
    }
    this.render();
  }

  onProposal(m) {
    const fresh = !this.proposal || this.proposal.t !== m.t;
    this.proposal = { ...m, receivedAt: performance.now() };
    if (fresh) {
      this.composed = null;
      this.sentFor = null;
      this.stopSentFor = null;
      if (m.countdown_stopped) this.say(...this.stoppedText(m.t, null));
      else this.say("");
    }
    if (m.mode) this.mode = m.mode;
    // The state comes only from the server's state messages: a held step is offered again
    // while the sortie is still holding.
    if (m.countdown_stopped) {
      this.countdown = null; // stopped before it opened: it waits for the overseer
    } else if (m.countdown_ms !== null && m.countdown_ms !== undefined && m.countdown_ms > 0) {
      this.countdown = { t: m.t, endsAt: performance.now() + m.countdown_ms, total: m.countdown_ms };
    } else {
      this.countdown = null;
    }
    if (m.checkpoint_id !== undefined && this.sortie) this.sortie.checkpoint_id = m.checkpoint_id;
  }

  /** The server stopped a countdown: show the step that now waits and what it proposes,
   * which may be later than the step this page showed when the key went (a short window). */
  onCountdownStopped(m) {
    this.countdown = null;
    if (m.t === null || m.t === undefined) {
      // No step was open when the stop arrived: the next one opens waiting for the overseer.
      this.say("countdown stopped: the next step waits for you", true);
      return;
    }
    const shown = this.proposal;
    if (m.proposal) {
      const same = shown && shown.t === m.t;
      if (!same) {
        this.composed = null; // composed for a step that flew: not for this one
        this.sentFor = null;
      }
      this.proposal = { ...m.proposal, receivedAt: same ? shown.receivedAt : performance.now() };
    } else if (shown && shown.t === m.t) {
      this.proposal = { ...shown, countdown_stopped: true, countdown_ms: null };
    }
    this.stopSentFor = m.t;
    this.say(...this.stoppedText(m.t, m.seen_t));
  }

  /** [text, warn] once step t waits for the overseer; seen: the step their key named. */
  stoppedText(t, seen) {
    const late = this.lateDecisionFor;
    let why = "";
    if (late !== null && late !== t) why = ` (your decision for t=${late} came after it flew: not applied)`;
    else if (seen !== null && seen !== undefined && seen !== t) why = ` (t=${seen}, the step you saw, flew before your key arrived)`;
    return [`countdown stopped at t=${t}${why}: decide with space or Enter`, Boolean(why)];
  }

  onStep(m) {
    if (this.proposal && this.proposal.t === m.t) this.proposal = null;
    if (this.countdown && this.countdown.t === m.t) this.countdown = null;
    if (this.sentFor === m.t) this.sentFor = null;
    this.composed = null;
    this.lastStep = m;
    const now = performance.now();
    this.stepTimes.push(now);
    if (this.stepTimes.length > 11) this.stepTimes.shift();
    if (m.stats && this.sortie) {
      this.sortie.steps = m.stats.steps;
      this.sortie.interventions = m.stats.interventions;
      this.chart.push({ t: m.t, rate: m.stats.intervention_rate_50, reward: m.stats.episode_reward });
    }
    if (m.done) {
      this.state = "ended";
      this.stateReason = m.end_reason ?? "";
    }
  }

  async onFrame(frame) {
    try {
      if (frame.kind === FRAME_RGB) {
        if (frame.t < this.lastRgbT) return;
        this.lastRgbT = frame.t;
        const image = await decodeImage(frame.payload, "image/jpeg");
        if (frame.t < this.lastRgbT) return; // a newer one was decoded meanwhile
        this.fpv.setRgb(image);
        $("fpv-empty").hidden = true;
        this.renderFpvNote();
      } else if (frame.kind === FRAME_MASK) {
        if (frame.t < this.lastMaskT) return;
        this.lastMaskT = frame.t;
        const image = await decodeImage(frame.payload, "image/png");
        if (frame.t < this.lastMaskT) return;
        this.fpv.setMask(image);
        $("fpv-empty").hidden = true;
      }
    } catch (err) {
      // A frame that does not decode is dropped; the next one replaces it.
      this.say(`frame t=${frame.t} did not decode (${err.message})`, true);
    }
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
    document.addEventListener("keydown", (event) => {
      if (event.ctrlKey || event.metaKey || event.altKey) return;
      const target = event.target;
      if (target instanceof HTMLElement && target.closest("input, select, textarea")) return;
      const key = event.key.length === 1 ? event.key.toLowerCase() : event.key;
      if (key === "Escape") {
        event.preventDefault();
        this.estop();
        return;
      }
      if (["Shift", "Control", "Alt", "Meta", "Tab"].includes(key)) return;
      this.stopCountdown();
      if (key === " ") {
        event.preventDefault(); // no page scroll, no click on a focused button
        if (!event.repeat) this.approve();
      } else if (key === "Enter") {
        event.preventDefault();
        if (!event.repeat) this.sendOverride();
      } else if (key === "Backspace" || key === "Delete") {
        event.preventDefault();
        this.clearComposed();
      } else if (key === "m") {
        this.fpv.toggleMask(); // the FPV's own note says on / off
        this.renderFpvNote();
      } else if (OVERRIDE_KEYS[key]) {
        event.preventDefault();
        const [branch, choice] = OVERRIDE_KEYS[key];
        this.compose(branch, choice, true);
      }
    });
    // A focused button would also "click" on a space keyup; that click is not a decision.
    document.addEventListener("keyup", (event) => {
      if (event.key === " " && !(event.target instanceof HTMLElement && event.target.closest("input, select, textarea"))) {
        event.preventDefault();
      }
    });
  }

  buildPad() {
    const pad = $("pad");
    pad.textContent = "";
    this.padButtons = [];
    BRANCH_LABELS.forEach((label, b) => {
      pad.append(el("span", { class: "branch", text: label }));
      const row = [];
      CHOICE_NAMES[b].forEach((name, c) => {
        const key = keyFor(b, c);
        const button = el("button", {
          type: "button",
          dataset: { branch: String(b), choice: String(c), testid: `pad-${b}-${c}` },
          "aria-label": `${label} ${name}${key ? ` (key ${key})` : ""}`,
          onclick: (e) => {
            e.currentTarget.blur();
            this.compose(b, c, false);
          },
        },
        el("span", {}, el("span", { text: name }), key ? el("kbd", { class: "k", text: key }) : null),
        el("span", { class: "p", text: "—" }),
        el("span", { class: "bar" }));
        row.push(button);
        pad.append(button);
      });
      this.padButtons.push(row);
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
    this.renderTopbar();
    this.renderProposal();
    this.renderControls();
  }

  renderTopbar() {
    const s = this.sortie;
    const bar = $("topbar");
    $("f-sortie").textContent = `sortie ${this.id}`;
    if (s) $("f-vehicle").textContent = `${s.vehicle} ${sortiePlace(s)}`;
    $("f-mode").textContent = this.mode.toUpperCase();
    const stateWord = STATE_WORDS[this.state] ?? this.state;
    const tone = this.failsafe ? "hold" : ({ holding: "hold", estop: "hold", ended: "end" }[this.state] ?? "");
    const said = (text) => String(text).toLowerCase().replace(/[^a-z]/g, "");
    const showReason = this.stateReason && ["holding", "estop", "ended", "paused"].includes(this.state) && said(this.stateReason) !== said(stateWord);
    const reason = showReason ? `: ${this.stateReason}` : "";
    $("f-state").replaceChildren(
      el("span", { class: `badge ${tone}`, dataset: { testid: "state" }, text: `${stateWord}${reason}` }),
      this.failsafe ? el("span", { class: "badge hold", text: ` FAILSAFE ${this.failsafe.kind}: ${this.failsafe.response}` }) : "",
    );
    const last = this.lastStep;
    if (last) {
      const kind = last.done ? "end" : last.intervened ? "override" : "agent";
      const word = last.done ? "end" : last.intervened ? "override" : "agent";
      $("f-last").hidden = false;
      $("f-last").replaceChildren(el("span", { class: `badge ${kind}`, title: "the last executed step", text: `t=${last.t} ${word}` }));
    }
    const ckptId = s?.checkpoint_id;
    const ckpt = this.checkpoints.get(ckptId);
    $("f-ckpt").textContent = ckptId === null || ckptId === undefined ? "ckpt —" : `ckpt ${ckptId}${ckpt ? ` (${ckpt.method})` : ""}`;
    // A swap is announced beside the id for the next CKPT_NOTICE_STEPS steps.
    const change = this.ckptChange;
    if (change && change.to === ckptId && (!last || last.t < change.t + CKPT_NOTICE_STEPS)) {
      $("f-ckpt").append(" ", el("span", {
        class: "badge hold",
        dataset: { testid: "ckpt-notice" },
        text: `NEW since t=${change.t} (was ckpt ${change.from ?? "—"})`,
      }));
    }
    const linkWords = {
      open: ["link ok", "ok"],
      connecting: ["connecting…", "hold"],
      lost: ["LINK LOST", "lost"],
      refused: ["LINK REFUSED", "lost"],
      closed: ["link closed", "lost"],
    }[this.link] ?? [this.link, "lost"];
    const linkBadge = el("span", { class: `badge ${linkWords[1]}`, dataset: { testid: "link" }, text: linkWords[0] });
    $("f-link").replaceChildren(linkBadge, this.link !== "open" && this.linkDetail ? ` ${this.linkDetail}` : "");
    $("f-hz").textContent = `${this.stepRate().toFixed(1)} Hz`;
    bar.dataset.tone = this.link !== "open" && this.link !== "connecting" ? "lost" : tone;
  }

  stepRate() {
    const times = this.stepTimes;
    if (times.length < 2) return 0;
    const now = performance.now();
    if (now - times[times.length - 1] > 5000) return 0; // not stepping any more
    return (times.length - 1) / ((times[times.length - 1] - times[0]) / 1000);
  }

  renderProposal() {
    const p = this.proposal;
    const why = this.whyNoDecision();
    const text = p ? p.describe || describeAction(p.action) : this.state === "ended" ? "sortie ended" : "no open step";
    $("proposal-what").textContent = p ? `space flies t=${p.t}:` : "";
    $("proposal-text").textContent = text;
    $("headline").classList.toggle("long", text.length > 28); // ~ what fits at 24px beside the prefix
    $("headline").title = text;
    $("reward-estimate").textContent = p && typeof p.reward_estimate === "number" ? `R̂φ ${p.reward_estimate.toFixed(2)}` : "R̂φ —";
    this.padButtons.forEach((row, b) => {
      row.forEach((button, c) => {
        const prob = p?.probs?.[b]?.[c];
        button.querySelector(".p").textContent = typeof prob === "number" ? formatProb(prob) : "—";
        button.querySelector(".bar").style.width = typeof prob === "number" ? `${(prob * 100).toFixed(0)}%` : "0";
        button.classList.toggle("proposed", Boolean(p) && p.action[b] === c);
        const chosen = Boolean(this.composed) && this.composed[b] === c;
        button.classList.toggle("chosen", chosen);
        button.classList.toggle("default-hold", chosen && c === 1 && !this.keyed.has(b));
        button.setAttribute("aria-pressed", chosen ? "true" : "false");
        button.disabled = this.link !== "open";
      });
    });
    const composedText = this.composed
      ? `override: ${describeAction(this.composed)}${p && sameAction(this.composed, p.action) ? " (same as the proposal)" : ""} — Enter sends`
      : "";
    $("composed").textContent = composedText;
    $("approve").disabled = Boolean(why);
    $("send-override").disabled = Boolean(why) || !this.composed;
    // Say why deciding is off; once the reason is gone, so is its message.
    const status = $("decide-status");
    if (why && (!status.textContent || status.textContent === this.shownWhy)) {
      this.say(why, true);
      this.shownWhy = why;
    } else if (!why && this.shownWhy && status.textContent === this.shownWhy) {
      this.say("");
      this.shownWhy = "";
    }
    document.querySelector(".proposal").classList.toggle("off", this.link !== "open");
    this.renderTimers();
  }

  renderTimers() {
    const bar = $("countdown");
    const status = $("decide-status");
    if (this.countdown) {
      const left = Math.max(0, this.countdown.endsAt - performance.now());
      bar.style.width = `${(left / this.countdown.total) * 100}%`;
      status.textContent = `veto: flies the proposal in ${(left / 1000).toFixed(1)} s — any key stops the countdown`;
      status.classList.add("warn");
    } else {
      bar.style.width = "0";
    }
    const p = this.proposal;
    if (p && !this.countdown && p.timeout_ms && this.state === "running" && this.sentFor !== p.t && this.link === "open") {
      const left = Math.max(0, p.timeout_ms - (performance.now() - p.receivedAt));
      if (!status.textContent || status.dataset.timer === "1") {
        status.textContent = `waiting for you: the vehicle holds in ${(left / 1000).toFixed(0)} s without a decision`;
        status.dataset.timer = "1";
        status.classList.remove("warn");
      }
    } else if (status.dataset.timer === "1") {
      status.textContent = "";
      status.dataset.timer = "";
    }
    $("f-hz").textContent = `${this.stepRate().toFixed(1)} Hz`;
  }

  renderFpvNote() {
    const t = this.lastRgbT >= 0 ? `t=${this.lastRgbT} · ` : "";
    $("fpv-note").replaceChildren(`${t}mask ${this.fpv.showMask ? "on" : "off"} `, el("kbd", { text: "m" }));
  }

  renderControls() {
    const st = this.state;
    const up = this.link === "open" || this.link === "connecting";
    // A MAVLink vehicle flies steps only once airborne (take off first).
    const grounded = Boolean(this.vehicle) && !this.vehicle.airborne;
    $("btn-start").disabled = st !== "ready" || grounded;
    $("btn-pause").disabled = !["running", "holding"].includes(st);
    $("btn-resume").disabled = !["paused", "estop"].includes(st) || grounded;
    $("btn-stop").disabled = st === "ended";
    $("estop").disabled = st === "ended";
    const you = this.youControl();
    $("btn-take").hidden = you;
    $("btn-release").hidden = !you;
    $("btn-take").disabled = st === "ended" || !up;
    if (this.vehicle) {
      this.vehicle.render(st);
      const seg = this.sortie?.segmenter;
      const params = seg?.params ? Object.entries(seg.params).map(([k, v]) => `${k} ${v}`).join(", ") : "";
      $("segmenter-used").textContent = seg ? `segmenter: ${seg.name}${params ? ` (${params})` : ""}` : "";
    }
    $("control-state").replaceChildren(
      you
        ? el("span", { class: "badge ok", text: "you control" })
        : el("span", { class: "badge hold", text: this.controller ? `watching · ${controllerName(this.controller)} controls` : "watching · nobody controls" }),
    );
  }
}

function controllerName(c) {
  return typeof c === "object" && c !== null ? c.username ?? String(c.id) : String(c);
}

function formatProb(p) {
  return p >= 0.995 ? "1.00" : p.toFixed(2).replace(/^0/, "");
}

// ---------------------------------------------------------------- boot

async function main() {
  const user = await requireRole(["overseer", "admin"], "overseer");
  if (!user) return;
  let consoleInfo = {};
  try {
    consoleInfo = await api("/api/console");
  } catch (err) {
    showError(err, "console settings");
  }
  const raw = new URLSearchParams(location.search).get("sortie");
  if (raw === null) {
    await showPicker(consoleInfo);
    return;
  }
  const id = Number(raw);
  if (!Number.isInteger(id) || id < 1) {
    showError(`"${raw}" is not a sortie id`, "address");
    await showPicker(consoleInfo);
    return;
  }
  document.title = `SPAR · sortie ${id}`;
  const view = new FlightView(id, user, consoleInfo);
  window.sparFlight = view; // for the browser tests and the curious: read-only use
  await view.open();
}

main().catch((err) => showError(err, "overseer page"));
