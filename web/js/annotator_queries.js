// The annotator's view of queries (steps the sortie's query rule asked; server/API.md
// StepPublic.query): the query's facts beside the decision, its mark on the timeline, and
// jumping to the next or previous one (keys q / Q). A query is relabelled with the same
// form as any decision: on an asked step the action selects are the demonstrated motion
// (with "intervention" unchecked it stays a demonstration; checked, it becomes an override).
import { describeAction } from "./actions.js";

/** The decision-card rows of an asked step (none for a step nobody asked). */
export function queryRows(step) {
  const q = step.query;
  if (!q) return [];
  const answer = q.answer === "demonstrated" ? `demonstrated ${describeAction(step.human_action)}` : "skipped (can't tell), then decided";
  const latency = typeof q.latency_ms === "number" ? ` in ${q.latency_ms.toFixed(0)} ms` : "";
  const score = typeof q.score === "number" ? q.score.toFixed(3) : "—";
  const p = typeof q.probability === "number" ? q.probability.toFixed(3) : "—";
  return [["query", `${q.rule} · score ${score} · inclusion p ${p} · ${answer}${latency}`]];
}

/** The timeline's query marks: answered blue, skipped grey (under the override marks). */
export function drawQueries(ctx, steps, x, H) {
  for (const s of steps) {
    if (!s.query) continue;
    ctx.fillStyle = s.query.answer === "demonstrated" ? "#3b82f6" : "#8b95a3";
    ctx.fillRect(x(s.t) - 1, H / 2, 2, H / 2);
  }
}

/** The t of the next (dir 1) or previous (dir -1) asked step from index i, or null. */
export function nextQuery(steps, i, dir) {
  for (let j = i + dir; j >= 0 && j < steps.length; j += dir) if (steps[j].query) return steps[j].t;
  return null;
}
