// The flight view's override pad and keys: one button per branch and choice, showing the
// proposal's probability of each, and the keyboard map (web/README.md, "Keys"). Both only
// call back into the flight view; what a decision does lives there.
import { BRANCH_LABELS, CHOICE_NAMES, OVERRIDE_KEYS, keyFor } from "./actions.js";
import { el } from "./api.js";

/** Fill ``pad`` with its buttons; a click composes (branch, choice). Returns the buttons,
 * one row per branch, for ``renderPad``. */
export function buildPad(pad, onChoose) {
  pad.textContent = "";
  const rows = [];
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
          onChoose(b, c);
        },
      },
      el("span", {}, el("span", { text: name }), key ? el("kbd", { class: "k", text: key }) : null),
      el("span", { class: "p", text: "—" }),
      el("span", { class: "bar" }));
      row.push(button);
      pad.append(button);
    });
    rows.push(row);
  });
  return rows;
}

/** Probabilities and the proposed choice from ``proposal`` (or none), the composed
 * override (branches never ``keyed`` hold, drawn dashed); buttons work while ``enabled``. */
export function renderPad(rows, proposal, composed, keyed, enabled) {
  const p = proposal;
  rows.forEach((row, b) => {
    row.forEach((button, c) => {
      const prob = p?.probs?.[b]?.[c];
      button.querySelector(".p").textContent = typeof prob === "number" ? formatProb(prob) : "—";
      button.querySelector(".bar").style.width = typeof prob === "number" ? `${(prob * 100).toFixed(0)}%` : "0";
      button.classList.toggle("proposed", Boolean(p) && p.action[b] === c);
      const chosen = Boolean(composed) && composed[b] === c;
      button.classList.toggle("chosen", chosen);
      button.classList.toggle("default-hold", chosen && c === 1 && !keyed.has(b));
      button.setAttribute("aria-pressed", chosen ? "true" : "false");
      button.disabled = !enabled;
    });
  });
}

function formatProb(p) {
  return p >= 0.995 ? "1.00" : p.toFixed(2).replace(/^0/, "");
}

/** The page's keys, outside form fields: ``on`` has estop, query(key) (an open DEMONSTRATE
 * prompt's, first; true when it took the key), anyKey (every key but Escape and bare
 * modifiers), approve, send, clear, toggleMask and compose(branch, choice). */
export function bindKeys(on) {
  document.addEventListener("keydown", (event) => {
    if (event.ctrlKey || event.metaKey || event.altKey) return;
    const target = event.target;
    if (target instanceof HTMLElement && target.closest("input, select, textarea")) return;
    const key = event.key.length === 1 ? event.key.toLowerCase() : event.key;
    if (key === "Escape") {
      event.preventDefault();
      on.estop();
      return;
    }
    if (["Shift", "Control", "Alt", "Meta", "Tab"].includes(key)) return;
    if (on.query?.(key)) {
      event.preventDefault(); // a DEMONSTRATE prompt took it (overseer_query.js)
      return;
    }
    on.anyKey();
    if (key === " ") {
      event.preventDefault(); // no page scroll, no click on a focused button
      if (!event.repeat) on.approve();
    } else if (key === "Enter") {
      event.preventDefault();
      if (!event.repeat) on.send();
    } else if (key === "Backspace" || key === "Delete") {
      event.preventDefault();
      on.clear();
    } else if (key === "m") {
      on.toggleMask();
    } else if (OVERRIDE_KEYS[key]) {
      event.preventDefault();
      const [branch, choice] = OVERRIDE_KEYS[key];
      on.compose(branch, choice);
    }
  });
  // A focused button would also "click" on a space keyup; that click is not a decision.
  document.addEventListener("keyup", (event) => {
    if (event.key === " " && !(event.target instanceof HTMLElement && event.target.closest("input, select, textarea"))) {
      event.preventDefault();
    }
  });
}
