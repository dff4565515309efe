// What the flight view shows, drawn from its state: the top bar (sortie, vehicle, mode,
// state, last step, checkpoint, link, step rate), the proposal and the pad, the veto and
// decision timers, the FPV note and the controls. Drawing never changes the state, apart
// from the message that says why deciding is off (view.shownWhy).
import { describeAction, sameAction } from "./actions.js";
import { el, sortiePlace } from "./api.js";
import { renderPad } from "./overseer_pad.js";

const $ = (id) => document.getElementById(id);
const CKPT_NOTICE_STEPS = 20; // how long the top bar announces new weights

export const STATE_WORDS = {
  ready: "READY",
  running: "RUNNING",
  paused: "PAUSED",
  holding: "HOLDING",
  estop: "E-STOP",
  ended: "ENDED",
};

/** The controller's name as the server gives it (a user record, an id or a name). */
export function controllerName(c) {
  return typeof c === "object" && c !== null ? c.username ?? String(c.id) : String(c);
}

/** The top bar: sortie, vehicle, mode, state (and failsafe), last step, checkpoint (and a
 * new one's notice), link, step rate; its tone colours the whole bar. */
export function renderTopbar(view) {
  const s = view.sortie;
  const bar = $("topbar");
  $("f-sortie").textContent = `sortie ${view.id}`;
  if (s) $("f-vehicle").textContent = `${s.vehicle} ${sortiePlace(s)}`;
  $("f-mode").textContent = view.mode.toUpperCase();
  const stateWord = STATE_WORDS[view.state] ?? view.state;
  const tone = view.failsafe ? "hold" : ({ holding: "hold", estop: "hold", ended: "end" }[view.state] ?? "");
  const said = (text) => String(text).toLowerCase().replace(/[^a-z]/g, "");
  const showReason = view.stateReason && ["holding", "estop", "ended", "paused"].includes(view.state) && said(view.stateReason) !== said(stateWord);
  const reason = showReason ? `: ${view.stateReason}` : "";
  $("f-state").replaceChildren(
    el("span", { class: `badge ${tone}`, dataset: { testid: "state" }, text: `${stateWord}${reason}` }),
    view.failsafe ? el("span", { class: "badge hold", text: ` FAILSAFE ${view.failsafe.kind}: ${view.failsafe.response}` }) : "",
  );
  const last = view.lastStep;
  if (last) {
    const kind = last.done ? "end" : last.intervened ? "override" : "agent";
    const word = last.done ? "end" : last.intervened ? "override" : "agent";
    $("f-last").hidden = false;
    $("f-last").replaceChildren(el("span", { class: `badge ${kind}`, title: "the last executed step", text: `t=${last.t} ${word}` }));
  }
  const ckptId = s?.checkpoint_id;
  const ckpt = view.checkpoints.get(ckptId);
  $("f-ckpt").textContent = ckptId === null || ckptId === undefined ? "ckpt —" : `ckpt ${ckptId}${ckpt ? ` (${ckpt.method})` : ""}`;
  // A swap is announced beside the id for the next CKPT_NOTICE_STEPS steps.
  const change = view.ckptChange;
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
  }[view.link] ?? [view.link, "lost"];
  const linkBadge = el("span", { class: `badge ${linkWords[1]}`, dataset: { testid: "link" }, text: linkWords[0] });
  $("f-link").replaceChildren(linkBadge, view.link !== "open" && view.linkDetail ? ` ${view.linkDetail}` : "");
  $("f-hz").textContent = `${stepRate(view).toFixed(1)} Hz`;
  bar.dataset.tone = view.link !== "open" && view.link !== "connecting" ? "lost" : tone;
}

function stepRate(view) {
  const times = view.stepTimes;
  if (times.length < 2) return 0;
  const now = performance.now();
  if (now - times[times.length - 1] > 5000) return 0; // not stepping any more
  return (times.length - 1) / ((times[times.length - 1] - times[0]) / 1000);
}

/** The proposal's headline and R-hat, the pad, the composed override, the decide buttons
 * and why they are off. */
export function renderProposal(view) {
  const p = view.proposal;
  const why = view.whyNoDecision();
  const text = p ? p.describe || describeAction(p.action) : view.state === "ended" ? "sortie ended" : "no open step";
  $("proposal-what").textContent = p ? `space flies t=${p.t}:` : "";
  $("proposal-text").textContent = text;
  $("headline").classList.toggle("long", text.length > 28); // ~ what fits at 24px beside the prefix
  $("headline").title = text;
  $("reward-estimate").textContent = p && typeof p.reward_estimate === "number" ? `R̂φ ${p.reward_estimate.toFixed(2)}` : "R̂φ —";
  renderPad(view.padButtons, p, view.composed, view.keyed, view.link === "open");
  const composedText = view.composed
    ? `override: ${describeAction(view.composed)}${p && sameAction(view.composed, p.action) ? " (same as the proposal)" : ""} — Enter sends`
    : "";
  $("composed").textContent = composedText;
  $("approve").disabled = Boolean(why);
  $("send-override").disabled = Boolean(why) || !view.composed;
  // Say why deciding is off; once the reason is gone, so is its message.
  const status = $("decide-status");
  if (why && (!status.textContent || status.textContent === view.shownWhy)) {
    view.say(why, true);
    view.shownWhy = why;
  } else if (!why && view.shownWhy && status.textContent === view.shownWhy) {
    view.say("");
    view.shownWhy = "";
  }
  document.querySelector(".proposal").classList.toggle("off", view.link !== "open");
  renderTimers(view);
}

/** The veto countdown and the decision timeout (every 200 ms as well as on a change). */
export function renderTimers(view) {
  const bar = $("countdown");
  const status = $("decide-status");
  if (view.countdown) {
    const left = Math.max(0, view.countdown.endsAt - performance.now());
    bar.style.width = `${(left / view.countdown.total) * 100}%`;
    status.textContent = `veto: flies the proposal in ${(left / 1000).toFixed(1)} s — any key stops the countdown`;
    status.classList.add("warn");
  } else {
    bar.style.width = "0";
  }
  const p = view.proposal;
  if (p && !view.countdown && p.timeout_ms && view.state === "running" && view.sentFor !== p.t && view.link === "open") {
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
  $("f-hz").textContent = `${stepRate(view).toFixed(1)} Hz`;
}

/** The note on the FPV: the drawn frame's t and whether the mask is on. */
export function renderFpvNote(view) {
  const t = view.shownRgbT >= 0 ? `t=${view.shownRgbT} · ` : "";
  $("fpv-note").replaceChildren(`${t}mask ${view.fpv.showMask ? "on" : "off"} `, el("kbd", { text: "m" }));
}

/** The sortie's buttons, the vehicle panel and who controls the sortie. */
export function renderControls(view) {
  const st = view.state;
  const up = view.link === "open" || view.link === "connecting";
  // A MAVLink vehicle flies steps only once airborne (take off first).
  const grounded = Boolean(view.vehicle) && !view.vehicle.airborne;
  $("btn-start").disabled = st !== "ready" || grounded;
  $("btn-pause").disabled = !["running", "holding"].includes(st);
  $("btn-resume").disabled = !["paused", "estop"].includes(st) || grounded;
  $("btn-stop").disabled = st === "ended";
  $("estop").disabled = st === "ended";
  const you = view.youControl();
  $("btn-take").hidden = you;
  $("btn-release").hidden = !you;
  $("btn-take").disabled = st === "ended" || !up;
  if (view.vehicle) {
    view.vehicle.render(st);
    const seg = view.sortie?.segmenter;
    const params = seg?.params ? Object.entries(seg.params).map(([k, v]) => `${k} ${v}`).join(", ") : "";
    $("segmenter-used").textContent = seg ? `segmenter: ${seg.name}${params ? ` (${params})` : ""}` : "";
  }
  $("control-state").replaceChildren(
    you
      ? el("span", { class: "badge ok", text: "you control" })
      : el("span", { class: "badge hold", text: view.controller ? `watching · ${controllerName(view.controller)} controls` : "watching · nobody controls" }),
  );
}
