// Two small strip charts on one canvas, no library: the intervention rate (moving
// average over the last 50 steps) and the episodic reward, against the step t.
// Each strip names itself and prints its latest value, so colour is never the only cue.

export const RATE_WINDOW = 50;

/** Moving average of the last `window` intervention flags (the API's intervention_rate_50). */
export function movingRate(flags, window = RATE_WINDOW) {
  const out = [];
  let sum = 0;
  flags.forEach((flag, i) => {
    sum += flag ? 1 : 0;
    if (i >= window) sum -= flags[i - window] ? 1 : 0;
    out.push(sum / Math.min(i + 1, window));
  });
  return out;
}

export class StatsChart {
  constructor(canvas) {
    this.canvas = canvas;
    this.points = []; // {t, rate, reward}
    this.resize = this.resize.bind(this);
    new ResizeObserver(this.resize).observe(canvas);
    this.resize();
  }

  resize() {
    const ratio = window.devicePixelRatio || 1;
    const { clientWidth: w, clientHeight: h } = this.canvas;
    this.canvas.width = Math.max(1, Math.round(w * ratio));
    this.canvas.height = Math.max(1, Math.round(h * ratio));
    this.draw();
  }

  /** Put the history (GET /steps when the page opens) before the points the live link
   * brought meanwhile; where both have a step, the live one stays. */
  prepend(points) {
    const firstLive = this.points.length ? this.points[0].t : Infinity;
    this.points = points.filter((p) => p.t < firstLive).concat(this.points);
    this.draw();
  }

  push(point) {
    const last = this.points[this.points.length - 1];
    if (last && point.t <= last.t) {
      // A resumed link replays the current step: keep one point per t.
      this.points = this.points.filter((p) => p.t < point.t);
    }
    this.points.push(point);
    this.draw();
  }

  draw() {
    const { canvas } = this;
    const ctx = canvas.getContext("2d");
    const ratio = window.devicePixelRatio || 1;
    const W = canvas.width / ratio;
    const H = canvas.height / ratio;
    ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
    ctx.clearRect(0, 0, W, H);
    const half = H / 2;
    const last = this.points[this.points.length - 1];
    const maxReward = Math.max(1, ...this.points.map((p) => p.reward));
    this.strip(ctx, 0, half, W, "intervention rate (50-step avg)", "rate", 1, "#e5484d",
      last ? `${(last.rate * 100).toFixed(0)} %` : "—");
    this.strip(ctx, half, half, W, "episodic reward", "reward", maxReward, "#2fb36b",
      last ? last.reward.toFixed(1) : "—");
  }

  strip(ctx, top, height, W, title, key, max, colour, value) {
    const left = 8;
    const labelW = 210;
    const plotL = left + labelW;
    const plotW = Math.max(10, W - plotL - 10);
    const plotT = top + 6;
    const plotH = height - 12;
    ctx.fillStyle = "#a3aab5";
    ctx.font = "13px system-ui, sans-serif";
    ctx.textBaseline = "middle";
    ctx.fillText(title, left, top + height / 2 - 8);
    ctx.fillStyle = "#e8eaed";
    ctx.font = "600 15px system-ui, sans-serif";
    ctx.fillText(value, left, top + height / 2 + 10);
    ctx.strokeStyle = "#353b45";
    ctx.lineWidth = 1;
    ctx.strokeRect(plotL + 0.5, plotT + 0.5, plotW, plotH);
    ctx.fillStyle = "#a3aab5";
    ctx.font = "11px system-ui, sans-serif";
    ctx.textAlign = "right";
    ctx.fillText(key === "rate" ? "1" : max.toFixed(0), plotL - 4, plotT + 5);
    ctx.fillText("0", plotL - 4, plotT + plotH - 4);
    ctx.textAlign = "left";
    const pts = this.points;
    if (pts.length < 1) return;
    const t0 = pts[0].t;
    const span = Math.max(1, pts[pts.length - 1].t - t0);
    ctx.strokeStyle = colour;
    ctx.lineWidth = 2;
    ctx.beginPath();
    pts.forEach((p, i) => {
      const x = plotL + ((p.t - t0) / span) * plotW;
      const y = plotT + plotH - (Math.min(p[key], max) / max) * plotH;
      if (i === 0) ctx.moveTo(x, y);
      else ctx.lineTo(x, y);
    });
    ctx.stroke();
  }
}
