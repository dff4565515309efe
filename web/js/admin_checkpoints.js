// The admin page's checkpoint views: the lineage as a tree (parent -> child, the active
// one marked, method and gate verdict on every node) and one checkpoint's stored gate
// report (GET /api/checkpoints/{id}) beside the figures of the checkpoint it was
// measured against.
import { el, formatTime } from "./api.js";
import { percent } from "./admin_charts.js";

/** The gate verdict in words: "gate passed", "gate FAILED", "not gated" or "root". */
export function gateWord(c) {
  if (c.gate_passed === true) return "gate passed";
  if (c.gate_passed === false) return "gate FAILED";
  return c.parent_id === null ? "root" : "not gated";
}

function gateTone(c) {
  if (c.gate_passed === true) return "ok";
  if (c.gate_passed === false) return "override";
  return "hold";
}

/**
 * Nested lists, one node per checkpoint, children under their parent (oldest first).
 * A checkpoint whose parent is not in the list starts a tree of its own.
 */
export function lineageTree(list, activeId, selectedId, onSelect) {
  const ids = new Set(list.map((c) => c.id));
  const children = new Map();
  for (const c of [...list].sort((a, b) => a.id - b.id)) {
    const parent = c.parent_id !== null && ids.has(c.parent_id) ? c.parent_id : null;
    if (!children.has(parent)) children.set(parent, []);
    children.get(parent).push(c);
  }
  const branch = (parent) =>
    el("ul", { class: parent === null ? "tree" : null },
      ...(children.get(parent) ?? []).map((c) => el("li", {},
        node(c, c.id === activeId, c.id === selectedId, onSelect),
        children.has(c.id) ? branch(c.id) : null)));
  return branch(null);
}

function node(c, isActive, isSelected, onSelect) {
  return el("button", {
    type: "button",
    class: `node${isActive ? " active" : ""}${isSelected ? " selected" : ""}`,
    dataset: { testid: `lineage-${c.id}` },
    "aria-pressed": isSelected ? "true" : "false",
    title: `checkpoint ${c.id}, parent ${c.parent_id ?? "none"}, ${c.status}, created ${formatTime(c.created_at)}`,
    onclick: () => onSelect(c.id),
  },
  el("span", { class: "num", text: `#${c.id}` }), " ",
  el("span", { text: c.method }), " ",
  el("span", { class: `tag ${gateTone(c)}`, text: gateWord(c) }),
  isActive ? el("span", { class: "badge ok", text: "ACTIVE" }) : null);
}

const fixed = (v, digits = 3) => (v === null || v === undefined || !Number.isFinite(v) ? "—" : v.toFixed(digits));

function signed(v, digits = 3) {
  if (v === null || v === undefined || !Number.isFinite(v)) return "—";
  return `${v >= 0 ? "+" : "−"}${Math.abs(v).toFixed(digits)}`;
}

function endReasons(summary) {
  const reasons = summary?.end_reasons ?? {};
  return Object.entries(reasons).map(([k, n]) => `${k} ${n}`).join(", ") || "—";
}

function agreement(share, n) {
  return share === null || share === undefined ? `— (0 steps)` : `${percent(share)} of ${n}`;
}

/** How the simulated verdict was reached: the paired test, where it stopped, its power. */
function simulatedVerdict(report) {
  const sim = report.simulated;
  if (!sim.power) {  // a report of the gate before paired tests: one absolute coverage floor
    const margin = report.settings?.margin;
    return `Floor: reference coverage ${fixed(sim.active.mean_coverage)} − margin ${margin ?? "?"} = ${fixed(sim.floor)}; this checkpoint flew ${fixed(sim.candidate.mean_coverage)} (${sim.candidate.mean_coverage >= sim.floor ? "at or above" : "below"} the floor).`;
  }
  const looks = report.settings?.looks ?? "?";
  const stop = sim.decision === "fail" ? "failed" : sim.decisive ? "passed, decisively better" : "passed";
  return `Paired episodes (same IC, same sampling stream): ${sim.episodes} of ${sim.episodes_planned} flown, ${stop} at look ${sim.stopped_at_look} of ${looks}; `
    + `one-sided paired t on reward and coverage, McNemar on safety endings, level ${sim.alpha} (interim ${sim.interim_alpha}); `
    + `floors ${sim.relative_floor} × reference: reward ${fixed(sim.floors.reward, 2)}, coverage ${fixed(sim.floors.coverage)}. `
    + `Power to fail a ${percent(sim.power.drop)} reward drop: ${percent(sim.power.power)} (false failures ${percent(sim.power.false_failure)}), simulated from the reference's own episodes.`;
}

/** The simulated evaluation: candidate and reference side by side, with the verdict. */
function simulatedTable(report) {
  const sim = report.simulated;
  if (!sim) return el("p", { class: "muted", text: "Not flown: a structural check failed first, so the weights never flew." });
  const cand = sim.candidate;
  const ref = sim.active;
  const row = (name, a, b, digits) => el("tr", {},
    el("th", { text: name }), el("td", { class: "num", text: fixed(a, digits) }),
    el("td", { class: "num", text: fixed(b, digits) }), el("td", { class: "num", text: signed(a - b, digits) }));
  return el("div", {},
    el("table", { class: "facts-table", dataset: { testid: "gate-simulated" } },
      el("thead", {}, el("tr", {}, el("th", { text: `${sim.episodes} held-out ICs` }), el("th", { text: "this checkpoint" }),
        el("th", { text: `reference (ckpt ${report.settings?.reference_checkpoint_id ?? "?"})` }), el("th", { text: "difference" }))),
      el("tbody", {},
        row("mean coverage", cand.mean_coverage, ref.mean_coverage, 3),
        row("mean reward", cand.mean_reward, ref.mean_reward, 2),
        row("mean steps", cand.mean_steps, ref.mean_steps, 1),
        row("safety-violation endings", cand.safety_violations, ref.safety_violations, 0),
        el("tr", {}, el("th", { text: "end reasons" }), el("td", { text: endReasons(cand) }), el("td", { text: endReasons(ref) }), el("td", {})))),
    el("p", { class: "muted", dataset: { testid: "gate-verdict-basis" }, text: simulatedVerdict(report) }));
}

/** The shadow evaluation: agreement with the overseer on sorties it was not trained on. */
function shadowTable(report) {
  const sh = report.shadow;
  if (!sh) return el("p", { class: "muted", text: "Not run: a structural check failed first." });
  if (!sh.candidate) return el("p", { class: "muted", text: `Shadow evaluation: ${sh.note ?? "no sortie to replay"}.` });
  const ref = report.settings?.reference_checkpoint_id ?? "?";
  return el("div", {},
    el("table", { class: "facts-table", dataset: { testid: "gate-shadow" } },
      el("thead", {}, el("tr", {}, el("th", { text: `replayed sorties ${sh.sortie_ids.join(", ")}` }),
        el("th", { text: "this checkpoint" }), el("th", { text: `reference (ckpt ${ref})` }))),
      el("tbody", {},
        el("tr", {}, el("th", { text: "agrees with the overseer at intervened steps" }),
          el("td", { class: "num", text: agreement(sh.candidate.agree_intervened, sh.candidate.intervened_steps) }),
          el("td", { class: "num", text: agreement(sh.active.agree_intervened, sh.active.intervened_steps) })),
        el("tr", {}, el("th", { text: "agrees with approved proposals" }),
          el("td", { class: "num", text: agreement(sh.candidate.agree_approved, sh.candidate.approved_steps) }),
          el("td", { class: "num", text: agreement(sh.active.agree_approved, sh.active.approved_steps) })))),
    el("p", { class: "muted", text: "Shadow figures are reported, not gated: they say whether the corrections were learned before the weights fly." }));
}

/**
 * One checkpoint's detail and stored gate report. `detail` is GET /api/checkpoints/{id};
 * `actions` are the buttons/forms the page wires (promote, roll back).
 */
export function gateReport(detail, activeId, actions) {
  const report = detail.gate_report;
  const isActive = detail.id === activeId;
  const head = el("div", { class: "report-head" },
    el("strong", { text: `Checkpoint ${detail.id} · ${detail.method}` }),
    el("span", { class: `tag ${gateTone(detail)}`, dataset: { testid: "gate-verdict" }, text: gateWord(detail) }),
    isActive ? el("span", { class: "badge ok", text: "ACTIVE" }) : el("span", { class: "muted", text: detail.status }),
    el("span", { class: "muted", text: `lineage ${detail.lineage.join(" → ")} · trained on sorties ${detail.trained_on.join(", ") || "—"}` }));
  const parts = [head];
  if (!report) {
    parts.push(el("p", { class: "muted", text: detail.parent_id === null ? "A root checkpoint (shipped or imported): no gate report." : "The gate has not run on this checkpoint yet." }));
  } else {
    parts.push(el("ul", { class: "checks", dataset: { testid: "gate-checks" } },
      ...report.checks.map((c) => el("li", { class: c.passed ? "pass" : "fail" },
        el("span", { class: `tag ${c.passed ? "ok" : "override"}`, text: c.passed ? "PASS" : "FAIL" }), " ",
        el("strong", { text: c.name }), ` — ${c.detail}`))));
    if (report.failures.length) {
      parts.push(el("p", { class: "fail-reasons", dataset: { testid: "gate-failures" }, text: `Failed: ${report.failures.join("; ")}` }));
    }
    parts.push(el("h3", { text: "Simulated evaluation" }), simulatedTable(report));
    parts.push(el("h3", { text: "Shadow evaluation on recorded sorties" }), shadowTable(report));
    const seconds = report.settings?.seconds;
    parts.push(el("p", { class: "muted small", text: `gate ${report.settings?.n_rivers ?? "?"} river(s) × ${report.settings?.ics_per_river ?? "?"} IC(s), preset ${report.settings?.preset ?? "?"}${Number.isFinite(seconds) ? `, ran in ${seconds.toFixed(1)} s` : ""}` }));
  }
  parts.push(actions);
  return el("div", { class: "gate-report" }, ...parts);
}
