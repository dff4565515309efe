// The flight view's DEMONSTRATE prompt: a step the policy's query rule picked asks the
// overseer which motion they would fly. The proposal (and the pad's probabilities) stay
// hidden until the answer is sent, so the answer is not anchored on it. Keys (also in the
// page's help, web/README.md "Keys"): the override keys pick a single-branch motion
// (w up, s down, a/d yaw left/right, i forward, k back, j/l lateral left/right), h holds,
// x is "can't tell" (a skip: no label; the step is then shown and decided as usual).
// Motions that move several branches at once (switches off) have buttons only.
import { describeAction, keyFor } from "./actions.js";
import { el } from "./api.js";

const $ = (id) => document.getElementById(id);
export const HOLD_KEY = "h";
export const SKIP_KEY = "x";

/** The key that answers with ``action`` ("" when it has none). */
export function motionKey(action) {
  const moved = action.map((c, b) => [b, c]).filter(([, c]) => c !== 1);
  if (moved.length === 0) return HOLD_KEY;
  return moved.length === 1 ? keyFor(moved[0][0], moved[0][1]) : "";
}

/** Why an answer cannot be sent now, or "" when it can. */
function whyNoAnswer(view) {
  if (view.link !== "open") return "link lost: answers are disabled";
  if (!view.youControl()) return "take control to answer";
  if (["ended", "estop", "paused"].includes(view.state)) return `the sortie is ${view.state}`;
  if (!view.query) return "no query is open";
  if (view.query.sent) return "answer sent, waiting for the server";
  return "";
}

/** Send the answer: a motion (a 4-list) or null for "can't tell". */
export function answerQuery(view, motion) {
  const why = whyNoAnswer(view);
  if (why) {
    view.say(why, true);
    return;
  }
  const { t } = view.query;
  const message = motion === null ? { type: "answer", t, skip: true } : { type: "answer", t, motion };
  if (!view.socket.send(message)) {
    view.say("link lost: not sent", true);
    return;
  }
  view.query.sent = true;
  view.say(motion === null ? `t=${t}: can't tell…` : `t=${t}: demonstrating ${describeAction(motion)}…`);
  view.render();
}

/** A key while a query is open: true when it answered (or was the query's to ignore). */
export function queryKey(view, key) {
  if (!view.query) return false;
  if (key === SKIP_KEY) {
    answerQuery(view, null);
    return true;
  }
  const motion = view.query.motions.find((m) => motionKey(m.action) === key);
  if (motion) {
    answerQuery(view, motion.action.slice());
    return true;
  }
  // Space, Enter and the rest do nothing on a query: nothing is approved unseen.
  return key !== "Escape" && key !== "m";
}

/** Apply a ``query`` message (server/API.md): the step waits for a demonstration. */
export function onQuery(view, m) {
  view.query = { ...m, sent: false };
  view.proposal = null; // never shown before the answer
  view.composed = null;
  view.countdown = null; // a query stops the countdown: the vehicle holds until answered
  if (m.labels) view.labels = m.labels;
  view.say(`t=${m.t}: DEMONSTRATE — which motion would you fly? (${SKIP_KEY} = can't tell)`);
}

/** Apply ``answered``: the answer is in; the proposal is named now. */
export function onAnswered(view, m) {
  if (view.query && view.query.t === m.t) view.query = null;
  const what = m.answer === "demonstrated" ? `demonstrated ${describeAction(m.motion)}` : "can't tell (skipped: decide it as usual)";
  view.say(`t=${m.t} ${what}; the policy had proposed ${m.proposed ?? "—"}`);
}

/** Show the prompt (and hide the proposal and its pad) while a query is open; the top
 * bar's labels used / budget. */
export function renderQuery(view) {
  const q = view.query;
  const box = $("demonstrate");
  // The proposal's headline, pad (its probabilities) and buttons go; its status line stays.
  $("proposal-section").classList.toggle("querying", Boolean(q));
  box.hidden = !q;
  const labels = view.labels;
  $("f-labels").hidden = !labels;
  if (labels) {
    $("f-labels").replaceChildren(el("span", {
      class: "badge",
      dataset: { testid: "labels" },
      title: "labels used (interventions + answered queries) / the sortie's label budget",
      text: `labels ${labels.labels_used}/${labels.label_budget}`,
    }));
  }
  if (!q) return;
  $("demonstrate-t").textContent = `t=${q.t}`;
  const disabled = Boolean(whyNoAnswer(view));
  const list = $("motions");
  if (list.dataset.t !== String(q.t)) {
    list.dataset.t = String(q.t);
    list.replaceChildren(...q.motions.map((m) => {
      const key = motionKey(m.action);
      return el("button", {
        type: "button",
        class: "motion",
        dataset: { testid: `motion-${m.action.join("")}`, action: m.action.join(",") },
        "aria-label": `${m.describe}${key ? ` (key ${key})` : ""}`,
        onclick: (e) => {
          e.currentTarget.blur();
          answerQuery(view, m.action.slice());
        },
      }, el("span", { text: m.describe }), key ? el("kbd", { class: "k", text: key }) : null);
    }));
  }
  for (const b of list.querySelectorAll("button")) b.disabled = disabled;
  $("cant-tell").disabled = disabled;
}

/** Wire the "can't tell" button. */
export function bindQuery(view) {
  $("cant-tell").addEventListener("click", (e) => {
    e.currentTarget.blur();
    answerQuery(view, null);
  });
}

