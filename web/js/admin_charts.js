// The admin page's two charts, inline SVG and no library: a retrain job's loss curve
// (per epoch, as the worker reports it) and the intervention rate per sortie and per
// checkpoint (GET /api/stats/interventions). Every line and bar carries its value or
// name in words, so colour is never the only cue.

const NS = "http://www.w3.org/2000/svg";

/** Create an SVG element with attributes and children. */
export function svg(tag, attrs = {}, ...children) {
  const node = document.createElementNS(NS, tag);
  for (const [key, value] of Object.entries(attrs)) {
    if (value === undefined || value === null) continue;
    if (key === "text") node.textContent = value;
    else node.setAttribute(key, String(value));
  }
  for (const child of children.flat()) {
    if (child) node.append(child);
  }
  return node;
}

const COLOURS = { loss: "#e8eaed", policy_loss: "#6cb6ff", reward_loss: "#f5b82e", rate: "#e5484d", active: "#2fb36b" };

/** "12 %" (or "—" when there is no rate). */
export function percent(rate) {
  return rate === null || rate === undefined ? "—" : `${(rate * 100).toFixed(0)} %`;
}

/** A finite [lo, hi] span around `values`, never empty (a flat line sits in the middle). */
function span(values) {
  const finite = values.filter((v) => Number.isFinite(v));
  if (!finite.length) return [0, 1];
  let lo = Math.min(...finite);
  let hi = Math.max(...finite);
  if (hi - lo < 1e-9) {
    lo -= 0.5;
    hi += 0.5;
  }
  return [lo, hi];
}

/** Three short numbers for a y axis: shortest form that still tells them apart. */
function tick(v) {
  const a = Math.abs(v);
  if (a >= 100) return v.toFixed(0);
  if (a >= 1) return v.toFixed(2);
  return v.toPrecision(2);
}

/**
 * The loss curve of one job: `epochs` = job.detail.epochs ([{epoch, loss, policy_loss,
 * reward_loss}]), `of` = the most epochs the job will run. Returns an <svg>.
 */
export function lossCurve(epochs, of, { width = 540, height = 190 } = {}) {
  const L = 56;
  const R = 150;
  const T = 12;
  const B = 30;
  const W = width - L - R;
  const H = height - T - B;
  const series = ["loss", "policy_loss", "reward_loss"].filter((k) => epochs.some((e) => Number.isFinite(e[k]) && e[k] !== 0) || k === "loss");
  const [lo, hi] = span(epochs.flatMap((e) => series.map((k) => e[k])));
  const last = Math.max(of || 1, ...epochs.map((e) => e.epoch), 1);
  const x = (epoch) => L + (last <= 1 ? W / 2 : ((epoch - 1) / (last - 1)) * W);
  const y = (v) => T + H - ((v - lo) / (hi - lo)) * H;
  const root = svg("svg", {
    class: "chart loss-curve",
    viewBox: `0 0 ${width} ${height}`,
    width,
    height,
    role: "img",
    "aria-label": epochs.length ? `loss per epoch, last epoch ${epochs[epochs.length - 1].epoch} of ${last}: loss ${tick(epochs[epochs.length - 1].loss)}` : "no epoch finished yet",
  });
  root.append(svg("rect", { x: L, y: T, width: W, height: H, class: "frame" }));
  for (const v of [lo, (lo + hi) / 2, hi]) {
    root.append(svg("text", { x: L - 6, y: y(v) + 4, class: "axis", "text-anchor": "end", text: tick(v) }));
  }
  root.append(svg("text", { x: L, y: height - 8, class: "axis", text: "epoch 1" }));
  root.append(svg("text", { x: L + W, y: height - 8, class: "axis", "text-anchor": "end", text: `epoch ${last}` }));
  if (!epochs.length) {
    root.append(svg("text", { x: L + W / 2, y: T + H / 2, class: "axis", "text-anchor": "middle", text: "waiting for the first epoch" }));
    return root;
  }
  series.forEach((key, i) => {
    const pts = epochs.filter((e) => Number.isFinite(e[key]));
    if (!pts.length) return;
    const d = pts.map((e, j) => `${j ? "L" : "M"}${x(e.epoch).toFixed(1)},${y(e[key]).toFixed(1)}`).join(" ");
    root.append(svg("path", { d, class: `line ${key}`, stroke: COLOURS[key], fill: "none", "stroke-width": key === "loss" ? 2.5 : 1.5 }));
    for (const e of pts) root.append(svg("circle", { cx: x(e.epoch), cy: y(e[key]), r: 2.5, fill: COLOURS[key] }));
    const lastPt = pts[pts.length - 1];
    root.append(svg("text", { x: L + W + 8, y: T + 14 + i * 18, class: "legend", fill: COLOURS[key], text: `${key.replace("_", " ")} ${tick(lastPt[key])}` }));
  });
  return root;
}

/**
 * The intervention rate per sortie (bars in flight order, checkpoints named under each)
 * and per checkpoint (one bar each, the active one marked). `stats` is the API's body.
 */
export function rateCharts(stats, activeId, { width = 1300, height = 230 } = {}) {
  const root = svg("svg", {
    class: "chart rate-chart",
    viewBox: `0 0 ${width} ${height}`,
    width,
    height,
    role: "img",
    "aria-label": rateSummary(stats),
  });
  const gap = 40;
  const perCkptW = Math.min(420, Math.max(260, stats.checkpoints.length * 70 + 80));
  const perSortieW = width - perCkptW - gap;
  bars(root, {
    x0: 0,
    width: perSortieW,
    height,
    title: "per sortie (reviewed steps, oldest left)",
    items: stats.sorties.map((s) => ({
      key: `s${s.sortie_id}`,
      rate: s.rate,
      label: `#${s.sortie_id}`,
      sub: s.by_checkpoint.map((c) => (c.checkpoint_id === null ? "—" : `c${c.checkpoint_id}`)).join("→"),
      title: `sortie ${s.sortie_id}: ${s.interventions} interventions in ${s.reviewed_steps} reviewed steps (${s.steps} steps); ${s.by_checkpoint.map((c) => `ckpt ${c.checkpoint_id ?? "none"} ${percent(c.rate)} of ${c.reviewed_steps}`).join(", ")}`,
      marked: false,
    })),
  });
  bars(root, {
    x0: perSortieW + gap,
    width: perCkptW,
    height,
    title: "per checkpoint (same steps)",
    items: stats.checkpoints.map((c) => ({
      key: `c${c.checkpoint_id}`,
      rate: c.rate,
      label: c.checkpoint_id === null ? "none" : `c${c.checkpoint_id}`,
      sub: c.checkpoint_id === activeId ? `${c.method ?? ""} ACTIVE` : (c.method ?? ""),
      title: `checkpoint ${c.checkpoint_id ?? "none"} (${c.method ?? "—"}): ${c.interventions} interventions in ${c.reviewed_steps} reviewed steps over ${c.sorties} sorties`,
      marked: c.checkpoint_id !== null && c.checkpoint_id === activeId,
    })),
  });
  return root;
}

/** The charts in one sentence (the SVG's accessible name). */
function rateSummary(stats) {
  const rated = stats.sorties.filter((s) => s.rate !== null);
  if (!rated.length) return "intervention rate: no reviewed step yet";
  const first = rated[0];
  const last = rated[rated.length - 1];
  return `intervention rate: sortie ${first.sortie_id} ${percent(first.rate)} … sortie ${last.sortie_id} ${percent(last.rate)}`;
}

function bars(root, { x0, width, height, title, items }) {
  const L = x0 + 50;
  const T = 26;
  const B = 40;
  const W = width - 50;
  const H = height - T - B;
  const y = (v) => T + H - v * H;
  root.append(svg("text", { x: x0, y: 14, class: "title", text: title }));
  root.append(svg("rect", { x: L, y: T, width: W, height: H, class: "frame" }));
  for (const v of [0, 0.5, 1]) {
    root.append(svg("text", { x: L - 6, y: y(v) + 4, class: "axis", "text-anchor": "end", text: `${v * 100} %` }));
    if (v > 0 && v < 1) root.append(svg("line", { x1: L, x2: L + W, y1: y(v), y2: y(v), class: "grid" }));
  }
  if (!items.length) {
    root.append(svg("text", { x: L + W / 2, y: T + H / 2, class: "axis", "text-anchor": "middle", text: "no stored steps yet" }));
    return;
  }
  const slot = W / items.length;
  const barW = Math.max(4, Math.min(48, slot * 0.7));
  const showLabels = slot >= 26; // below that, names go to the tooltips only
  items.forEach((item, i) => {
    const cx = L + slot * (i + 0.5);
    const g = svg("g", { class: `bar${item.marked ? " marked" : ""}`, "data-key": item.key });
    g.append(svg("title", { text: item.title }));
    if (item.rate === null) {
      g.append(svg("text", { x: cx, y: T + H - 4, class: "axis", "text-anchor": "middle", text: "n/a" }));
    } else {
      const top = y(item.rate);
      g.append(svg("rect", { x: cx - barW / 2, y: top, width: barW, height: Math.max(1, T + H - top), fill: item.marked ? COLOURS.active : COLOURS.rate }));
      if (showLabels) g.append(svg("text", { x: cx, y: Math.max(T + 10, top - 4), class: "value", "text-anchor": "middle", text: percent(item.rate) }));
    }
    if (showLabels) {
      g.append(svg("text", { x: cx, y: T + H + 14, class: "axis", "text-anchor": "middle", text: item.label }));
      g.append(svg("text", { x: cx, y: T + H + 28, class: "axis small", "text-anchor": "middle", text: item.sub }));
    }
    root.append(g);
  });
}
