// What the link brings the flight view: the server's WebSocket messages (server/API.md)
// and the binary FPV and mask frames, applied to the view's state; a message then redraws
// the view. Telemetry redraws only the vehicle panel (four times a second).
import { describeAction } from "./actions.js";
import { ApiError, showError } from "./api.js";
import { decodeImage } from "./fpv.js";
import { onAnswered, onQuery } from "./overseer_query.js";
import { renderControls, renderFpvNote } from "./overseer_render.js";
import { FRAME_MASK, FRAME_RGB } from "./ws.js";

const $ = (id) => document.getElementById(id);

/** One JSON message from the sortie's WebSocket. */
export function applyMessage(view, m) {
  switch (m.type) {
    case "hello":
      view.applySortie(m.sortie);
      view.labels = m.sortie.labels ?? view.labels;
      view.youControlFlag = Boolean(m.you_control);
      break;
    case "state":
      if (m.state === "running") view.failsafe = null;
      view.state = m.state;
      view.stateReason = m.reason ?? "";
      view.controller = m.controller ?? null;
      if (m.mode) view.mode = m.mode;
      if (m.labels) view.labels = m.labels;
      if (m.state === "ended") view.proposal = view.query = null;
      break;
    case "proposal":
      if (view.query && view.query.t === m.t) view.query = null; // skipped: shown now
      onProposal(view, m);
      break;
    case "query":
      onQuery(view, m);
      break;
    case "answered":
      onAnswered(view, m);
      break;
    case "step":
      onStep(view, m);
      break;
    case "hold":
      // A hold also follows an e-stop or a pause; those states say more, keep them.
      if (!["estop", "paused", "ended"].includes(view.state)) {
        view.state = "holding";
        view.stateReason = m.reason ?? "hold";
        view.say(`vehicle holding (${view.stateReason}): the step stays open, approve or override to fly it`, true);
      }
      view.stopCountdownLocally();
      break;
    case "failsafe":
      // MAVLink vehicles: the vehicle's own safety response; the state message follows.
      view.failsafe = m;
      view.say(`FAILSAFE ${m.kind} at t=${m.t}: ${m.reason} — vehicle: ${m.response}`, true);
      break;
    case "telemetry": {
      // Four times a second: the panel, and the controls only when airborne flips.
      const was = view.vehicle?.airborne;
      view.vehicle?.update(m);
      if (view.vehicle && was !== view.vehicle.airborne) renderControls(view);
      return;
    }
    case "retrain":
      view.say(`retraining from the flown steps (job ${m.job_id}, after t=${m.t}); new weights arrive between two steps`);
      break;
    case "checkpoint":
      if (view.sortie) {
        view.ckptChange = { from: view.sortie.checkpoint_id, to: m.checkpoint_id, t: m.t };
        view.sortie.checkpoint_id = m.checkpoint_id;
      }
      view.loadCheckpoints().then(() => view.render());
      break;
    case "countdown_stopped":
      onCountdownStopped(view, m);
      break;
    case "decided":
      if (view.sentFor === m.t) view.sentFor = null;
      view.say(`t=${m.t} ${m.intervened ? "override" : "approval"} accepted: flew ${describeAction(m.executed)}`);
      if (view.proposal && view.proposal.t === m.t) view.proposal = null;
      break;
    case "error":
      if (m.t !== undefined && view.sentFor === m.t) view.sentFor = null;
      if (view.query && view.query.t === m.t) view.query.sent = false; // refused: answer again
      if (m.countdown_stopped) {
        // Veto mode: the decision came after its step flew. It was not applied; the step
        // open now waits instead, and countdown_stopped (next) offers it to decide.
        if (view.proposal && view.proposal.t === m.t) view.proposal = null;
        view.lateDecisionFor = m.t;
        const waiting = m.waiting_t === null || m.waiting_t === undefined ? "the next step" : `t=${m.waiting_t}`;
        view.say(`t=${m.t} flew before your decision arrived: not applied; ${waiting} waits for you`, true);
        break;
      }
      showError(new ApiError(m.code, m.detail, "ws"), m.t !== undefined ? `step ${m.t}` : "link");
      view.say(`refused (${m.code}): ${m.detail}`, true);
      break;
    default:
      break;
  }
  view.render();
}

function onProposal(view, m) {
  const fresh = !view.proposal || view.proposal.t !== m.t;
  view.proposal = { ...m, receivedAt: performance.now() };
  if (fresh) {
    view.composed = null;
    view.sentFor = null;
    view.stopSentFor = null;
    if (m.countdown_stopped) view.say(...stoppedText(view, m.t, null));
    else view.say("");
  }
  if (m.mode) view.mode = m.mode;
  // The state comes only from the server's state messages: a held step is offered again
  // while the sortie is still holding.
  if (m.countdown_stopped) {
    view.countdown = null; // stopped before it opened: it waits for the overseer
  } else if (m.countdown_ms !== null && m.countdown_ms !== undefined && m.countdown_ms > 0) {
    view.countdown = { t: m.t, endsAt: performance.now() + m.countdown_ms, total: m.countdown_ms };
  } else {
    view.countdown = null;
  }
  if (m.checkpoint_id !== undefined && view.sortie) view.sortie.checkpoint_id = m.checkpoint_id;
}

/** The server stopped a countdown: show the step that now waits and what it proposes,
 * which may be later than the step this page showed when the key went (a short window). */
function onCountdownStopped(view, m) {
  view.countdown = null;
  if (m.t === null || m.t === undefined) {
    // No step was open when the stop arrived: the next one opens waiting for the overseer.
    view.say("countdown stopped: the next step waits for you", true);
    return;
  }
  const shown = view.proposal;
  if (m.proposal) {
    const same = shown && shown.t === m.t;
    if (!same) {
      view.composed = null; // composed for a step that flew: not for this one
      view.sentFor = null;
    }
    view.proposal = { ...m.proposal, receivedAt: same ? shown.receivedAt : performance.now() };
  } else if (shown && shown.t === m.t) {
    view.proposal = { ...shown, countdown_stopped: true, countdown_ms: null };
  }
  view.stopSentFor = m.t;
  view.say(...stoppedText(view, m.t, m.seen_t));
}

/** [text, warn] once step t waits for the overseer; seen: the step their key named. */
function stoppedText(view, t, seen) {
  const late = view.lateDecisionFor;
  let why = "";
  if (late !== null && late !== t) why = ` (your decision for t=${late} came after it flew: not applied)`;
  else if (seen !== null && seen !== undefined && seen !== t) why = ` (t=${seen}, the step you saw, flew before your key arrived)`;
  return [`countdown stopped at t=${t}${why}: decide with space or Enter`, Boolean(why)];
}

function onStep(view, m) {
  if (view.proposal && view.proposal.t === m.t) view.proposal = null;
  if (view.query && view.query.t === m.t) view.query = null;
  if (m.labels) view.labels = m.labels;
  if (view.countdown && view.countdown.t === m.t) view.countdown = null;
  if (view.sentFor === m.t) view.sentFor = null;
  view.composed = null;
  view.lastStep = m;
  const now = performance.now();
  view.stepTimes.push(now);
  if (view.stepTimes.length > 11) view.stepTimes.shift();
  if (m.stats && view.sortie) {
    view.sortie.steps = m.stats.steps;
    view.sortie.interventions = m.stats.interventions;
    view.chart.push({ t: m.t, rate: m.stats.intervention_rate_50, reward: m.stats.episode_reward });
  }
  if (m.done) {
    view.state = "ended";
    view.stateReason = m.end_reason ?? "";
  }
}

/** One binary frame (RGB JPEG or mask PNG); older than the shown one: dropped. */
export async function applyFrame(view, frame) {
  try {
    if (frame.kind === FRAME_RGB) {
      if (frame.t < view.lastRgbT) return;
      view.lastRgbT = frame.t;
      const image = await decodeImage(frame.payload, "image/jpeg");
      // Drop it only if a newer one was drawn meanwhile: dropping it because a newer one
      // merely arrived would draw nothing at all while frames come faster than they decode.
      if (frame.t < view.shownRgbT) return;
      view.shownRgbT = frame.t;
      view.fpv.setRgb(image);
      $("fpv-empty").hidden = true;
      renderFpvNote(view);
    } else if (frame.kind === FRAME_MASK) {
      if (frame.t < view.lastMaskT) return;
      view.lastMaskT = frame.t;
      const image = await decodeImage(frame.payload, "image/png");
      if (frame.t < view.shownMaskT) return;
      view.shownMaskT = frame.t;
      view.fpv.setMask(image);
      $("fpv-empty").hidden = true;
    }
  } catch (err) {
    // A frame that does not decode is dropped; the next one replaces it.
    view.say(`frame t=${frame.t} did not decode (${err.message})`, true);
  }
}
