// The annotator's page: filter stored sorties, scrub one step by step (FPV, mask,
// proposal, decision), relabel a decision with a reason. The original decision and
// every revision stay visible; the address always names the view
// (/annotator.html?sortie=12&t=40 plus the list's filters), so it can be pasted.
import { drawQueries, nextQuery, queryRows } from "./annotator_queries.js";
import { RelabelForm, effective } from "./annotator_relabel.js";
import { BRANCH_LABELS, CHOICE_NAMES, describeAction } from "./actions.js";
import { api, el, formatTime, requireRole, showError, sortiePlace } from "./api.js";
import { FpvView, decodeImage } from "./fpv.js";

const $ = (id) => document.getElementById(id);
const PAGE = 50;
const FILTERS = ["since", "until", "vehicle", "checkpoint_id", "has_interventions"];
const FRAME_CACHE = 48;

class Annotator {
  constructor(user) {
    this.user = user;
    // The form relabels the open step (none while another loads), then shows it again.
    this.relabel = new RelabelForm(user, {
      current: () => (this.detail && this.detail.t === this.t ? this.detail : null),
      saved: () => this.goTo(this.t),
    });
    this.offset = 0;
    this.sortie = null;
    this.steps = []; // StepPublic list of the open sortie, in t order
    this.t = 0;
    this.detail = null; // the open step with its history
    this.frames = new Map(); // sha -> Promise<ImageBitmap>, a small LRU
    this.fpv = new FpvView($("step-fpv"));
    this.loadToken = 0;
  }

  async start() {
    this.relabel.build();
    this.bindInputs();
    this.readFiltersFromUrl();
    await this.loadCheckpointFilter();
    await this.loadList();
    const params = new URLSearchParams(location.search);
    const sortie = params.get("sortie");
    if (sortie !== null) {
      const id = Number(sortie);
      const t = Number(params.get("t") ?? 0);
      if (!Number.isInteger(id) || id < 1) showError(`"${sortie}" is not a sortie id`, "address");
      else await this.openSortie(id, Number.isInteger(t) && t >= 0 ? t : 0);
    }
  }

  // ---- address

  readFiltersFromUrl() {
    const params = new URLSearchParams(location.search);
    for (const name of FILTERS) {
      const input = $("filters").elements[name];
      if (params.has(name)) input.value = params.get(name);
    }
    this.offset = Math.max(0, Number(params.get("offset") ?? 0) || 0);
  }

  writeUrl(push) {
    const params = new URLSearchParams();
    for (const name of FILTERS) {
      const value = $("filters").elements[name].value.trim();
      if (value) params.set(name, value);
    }
    if (this.offset) params.set("offset", this.offset);
    if (this.sortie) {
      params.set("sortie", this.sortie.id);
      params.set("t", this.t);
    }
    const url = `${location.pathname}?${params}`;
    if (push) history.pushState(null, "", url);
    else history.replaceState(null, "", url);
    $("f-where").textContent = this.sortie ? `sortie ${this.sortie.id} · t=${this.t}` : "pick a sortie";
  }

  // ---- sortie list

  filterQuery() {
    const form = $("filters").elements;
    const q = { limit: PAGE, offset: this.offset };
    if (form.since.value) q.since = `${form.since.value}T00:00:00Z`;
    if (form.until.value) q.until = `${form.until.value}T23:59:59Z`;
    if (form.vehicle.value.trim()) q.vehicle = form.vehicle.value.trim();
    if (form.checkpoint_id.value) q.checkpoint_id = form.checkpoint_id.value;
    if (form.has_interventions.value) q.has_interventions = form.has_interventions.value;
    return q;
  }

  async loadCheckpointFilter() {
    const select = $("flt-ckpt");
    const wanted = select.value || new URLSearchParams(location.search).get("checkpoint_id") || "";
    try {
      const list = await api("/api/checkpoints");
      for (const c of list) select.append(el("option", { value: String(c.id), text: `${c.id} · ${c.method} · ${c.status}` }));
      select.value = wanted;
    } catch (err) {
      showError(err, "checkpoints");
    }
  }

  async loadList() {
    const body = $("sortie-table").querySelector("tbody");
    let page;
    try {
      page = await api("/api/sorties", { query: this.filterQuery() });
    } catch (err) {
      showError(err, "sorties");
      return;
    }
    body.textContent = "";
    for (const s of page.items) {
      const row = el("tr", {
        tabindex: "0",
        dataset: { id: String(s.id), testid: `sortie-row-${s.id}` },
        "aria-selected": this.sortie?.id === s.id ? "true" : "false",
        onclick: () => this.openSortie(s.id, 0, true),
        onkeydown: (e) => {
          if (e.key === "Enter") this.openSortie(s.id, 0, true);
        },
      },
      el("td", { class: "num", text: s.id }),
      el("td", { title: formatTime(s.started_at), text: shortTime(s.started_at) || "not started" }),
      el("td", { text: `${s.vehicle} ${sortiePlace(s)}` }),
      el("td", { class: "num", text: s.checkpoint_id ?? "—" }),
      el("td", { class: "num", text: s.steps }),
      el("td", { class: "num", text: s.interventions }),
      el("td", { text: s.end_reason ?? (s.live ? "live" : s.state) }));
      body.append(row);
    }
    $("list-empty").hidden = page.items.length > 0;
    const last = Math.min(page.total, page.offset + page.items.length);
    $("list-count").textContent = page.total ? `${page.offset + 1}–${last} of ${page.total}` : "0 sorties";
    $("page-prev").disabled = this.offset === 0;
    $("page-next").disabled = last >= page.total;
  }

  // ---- one sortie

  async openSortie(id, t, push = false) {
    const token = ++this.loadToken;
    let sortie;
    const steps = [];
    try {
      sortie = await api(`/api/sorties/${id}`);
      for (let offset = 0; ; offset += 100) {
        const page = await api(`/api/sorties/${id}/steps`, { query: { offset, limit: 100 } });
        steps.push(...page.items);
        if (page.items.length === 0 || offset + page.items.length >= page.total) break;
      }
    } catch (err) {
      showError(err, `sortie ${id}`);
      return;
    }
    if (token !== this.loadToken) return; // another sortie was chosen meanwhile
    this.sortie = sortie;
    this.steps = steps;
    for (const row of $("sortie-table").querySelectorAll("tbody tr")) {
      row.setAttribute("aria-selected", row.dataset.id === String(id) ? "true" : "false");
    }
    $("scrub-empty").hidden = steps.length > 0;
    $("scrub-body").hidden = steps.length === 0;
    if (steps.length === 0) {
      $("scrub-empty").textContent = `Sortie ${id} has no recorded steps yet.`;
      this.writeUrl(push);
      return;
    }
    const scrubber = $("scrubber");
    scrubber.max = String(steps[steps.length - 1].t);
    $("scrub-title").textContent = `sortie ${id}`;
    $("scrub-summary").textContent =
      `${sortie.vehicle} ${sortiePlace(sortie)} · IC ${sortie.ic_seed} · ${sortie.mode} · ${steps.length} steps · ${sortie.interventions} interventions · ${sortie.end_reason ?? sortie.state}`;
    await this.goTo(Math.min(t, steps.length - 1), push);
  }

  indexOfT(t) {
    return this.steps.findIndex((s) => s.t === t);
  }

  async goTo(t, push = false) {
    if (!this.steps.length) return;
    const clamped = Math.max(this.steps[0].t, Math.min(t, this.steps[this.steps.length - 1].t));
    this.t = clamped;
    $("scrubber").value = String(clamped);
    this.writeUrl(push);
    this.drawTimeline();
    const summary = this.steps[this.indexOfT(clamped)];
    if (summary) this.renderStep(summary, null);
    const token = ++this.loadToken;
    try {
      const detail = await api(`/api/sorties/${this.sortie.id}/steps/${clamped}`);
      if (token !== this.loadToken) return;
      this.detail = detail;
      const i = this.indexOfT(clamped);
      if (i >= 0) this.steps[i] = { ...this.steps[i], ...detail };
      this.renderStep(detail, detail.history ?? []);
      this.drawTimeline();
    } catch (err) {
      if (token === this.loadToken) showError(err, `step ${clamped}`);
    }
  }

  /** Next (dir=1) or previous (dir=-1) step that is an intervention, as it stands now. */
  jumpIntervention(dir) {
    const i = this.indexOfT(this.t);
    for (let j = i + dir; j >= 0 && j < this.steps.length; j += dir) {
      if (effective(this.steps[j]).intervened) return this.goTo(this.steps[j].t);
    }
    return undefined;
  }

  // ---- drawing

  drawTimeline() {
    const canvas = $("timeline");
    const ratio = window.devicePixelRatio || 1;
    canvas.width = Math.max(1, Math.round(canvas.clientWidth * ratio));
    canvas.height = Math.max(1, Math.round(canvas.clientHeight * ratio));
    const ctx = canvas.getContext("2d");
    ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
    const W = canvas.clientWidth;
    const H = canvas.clientHeight;
    ctx.clearRect(0, 0, W, H);
    ctx.fillStyle = "#252a32";
    ctx.fillRect(0, 6, W, H - 12);
    const n = this.steps.length;
    const last = this.steps[n - 1]?.t ?? 0;
    const x = (t) => (last === 0 ? W / 2 : 8 + (t / last) * (W - 16));
    drawQueries(ctx, this.steps, x, H);
    for (const s of this.steps) {
      if (effective(s).intervened) {
        ctx.fillStyle = "#e5484d";
        ctx.fillRect(x(s.t) - 1, 0, 2, H);
      }
      if (s.done) {
        ctx.fillStyle = "#f78c1e";
        ctx.fillRect(x(s.t) - 2, 0, 4, H);
      }
    }
    ctx.fillStyle = "#e8eaed";
    ctx.beginPath();
    ctx.moveTo(x(this.t) - 6, 0);
    ctx.lineTo(x(this.t) + 6, 0);
    ctx.lineTo(x(this.t), 8);
    ctx.fill();
    ctx.fillRect(x(this.t) - 1, 0, 2, H);
  }

  async renderStep(step, historyList) {
    this.renderProposal(step);
    this.renderDecision(step);
    if (historyList) {
      this.renderHistory(step, historyList);
      this.relabel.fill(step);
    }
    await this.renderFrames(step);
  }

  async renderFrames(step) {
    const t = step.t;
    const note = $("media-note");
    try {
      const [rgb, mask] = await Promise.all([
        step.rgb_frame ? this.frame(step.rgb_frame) : null,
        step.mask_frame ? this.frame(step.mask_frame) : null,
      ]);
      if (t !== this.t) return;
      this.fpv.rgb = rgb;
      if (mask) this.fpv.setMask(mask);
      else {
        this.fpv.mask = null;
        this.fpv.draw();
      }
      $("step-mask").src = step.mask_frame ? this.frameUrl(step.mask_frame) : "";
      note.replaceChildren(
        `t=${t} · ${rgb ? "" : "no RGB frame stored · "}mask overlay ${this.fpv.showMask ? "on" : "off"} `,
        el("kbd", { text: "m" }),
      );
    } catch (err) {
      if (t === this.t) note.textContent = `t=${t} · frame not available (${err.message})`;
    }
  }

  // The sortie named too: a frame lives on the server that recorded it, and this one
  // fetches it from there when it is not its own (several servers on one store).
  frameUrl(sha) {
    const sortie = this.sortie ? `?sortie=${this.sortie.id}` : "";
    return `/api/frames/${encodeURIComponent(sha)}${sortie}`;
  }

  frame(sha) {
    if (this.frames.has(sha)) {
      const hit = this.frames.get(sha);
      this.frames.delete(sha);
      this.frames.set(sha, hit);
      return hit;
    }
    const promise = fetch(this.frameUrl(sha), { credentials: "same-origin" }).then(async (res) => {
      if (!res.ok) throw new Error(`${res.status}`);
      return decodeImage(await res.blob());
    });
    promise.catch(() => this.frames.delete(sha));
    this.frames.set(sha, promise);
    if (this.frames.size > FRAME_CACHE) this.frames.delete(this.frames.keys().next().value);
    return promise;
  }

  renderProposal(step) {
    const body = $("proposal-table").querySelector("tbody");
    body.textContent = "";
    BRANCH_LABELS.forEach((label, b) => {
      const probs = step.branch_probs?.[b] ?? [];
      const cells = CHOICE_NAMES[b].map((name, c) => {
        const p = probs[c];
        const mine = step.agent_action?.[b] === c;
        return el("td", { class: mine ? "num agent-choice" : "num", text: `${name} ${typeof p === "number" ? p.toFixed(2) : "—"}` });
      });
      body.append(el("tr", {}, el("td", { text: label }), el("td", { text: CHOICE_NAMES[b][step.agent_action?.[b]] ?? "—" }), ...cells));
    });
  }

  renderDecision(step) {
    const eff = effective(step);
    const tag = step.done ? ["end", "END"] : eff.intervened ? ["override", "OVERRIDE"] : ["agent", "AGENT"];
    $("decision-tag").replaceChildren(
      el("span", { class: `tag ${tag[0]}`, text: tag[1] }),
      eff.revision ? el("span", { class: "tag hold", text: ` relabelled (rev ${eff.revision})` }) : "",
    );
    const rows = [
      ["t", `${step.t}${step.done ? ` · end: ${step.end_reason ?? "done"}` : ""} · checkpoint ${step.checkpoint_id ?? "—"} · ${formatTime(step.recorded_at)}`],
      ["as recorded", step.intervened ? `override: ${describeAction(step.human_action)}` : step.query?.answer === "demonstrated" ? `demonstrated: ${describeAction(step.human_action)}` : "approved"],
      ["executed", describeAction(step.executed_action)],
      ["decided by", `${step.decided_by ?? "—"} (${step.decision_source ?? "?"})${typeof step.decision_latency_ms === "number" ? ` in ${step.decision_latency_ms.toFixed(0)} ms` : ""}`],
      ["reward", `true ${fmt(step.true_reward)} · estimated ${fmt(step.estimated_reward)} · log p ${fmt(step.agent_logp)}`],
      ["label, excl.", `${fmt(step.label)} · ${step.excluded ? "excluded" : "kept"}`],
      ["now counts as", `${eff.intervened ? `override: ${describeAction(eff.human_action)}` : "approved"} · label ${fmt(eff.label)}${eff.excluded ? " · excluded" : ""}`],
      ...queryRows(step),
    ];
    $("decision-facts").replaceChildren(...rows.map(([k, v]) => el("tr", {}, el("th", { text: k }), el("td", { text: String(v) }))));
  }

  renderHistory(step, list) {
    const ol = $("history");
    ol.textContent = "";
    const original = list.find((r) => r.revision === 0);
    const entries = original
      ? list
      : [{ revision: 0, author: step.decided_by ?? step.decision_source, created_at: step.recorded_at, reason: "as recorded", human_action: step.human_action, intervened: step.intervened, label: step.label, excluded: step.excluded }, ...list];
    for (const r of entries.sort((a, b) => a.revision - b.revision)) {
      const what = r.intervened ? `override: ${describeAction(r.human_action)}` : "approved";
      ol.append(
        el("li", { dataset: { revision: String(r.revision) } },
          el("strong", { text: r.revision === 0 ? "original" : `rev ${r.revision}` }),
          ` · ${what} · label ${fmt(r.label)}${r.excluded ? " · excluded" : ""} · `,
          el("span", { class: "muted", text: `${r.author ?? (r.revision === 0 ? step.decided_by ?? step.decision_source : null) ?? "?"}, ${formatTime(r.created_at)}` }),
          r.reason ? el("div", { class: "muted", text: `“${r.reason}”` }) : null),
      );
    }
  }

  // ---- input

  bindInputs() {
    $("filters").addEventListener("submit", (e) => {
      e.preventDefault();
      this.offset = 0;
      this.writeUrl(true);
      this.loadList();
    });
    $("page-prev").addEventListener("click", () => {
      this.offset = Math.max(0, this.offset - PAGE);
      this.writeUrl(false);
      this.loadList();
    });
    $("page-next").addEventListener("click", () => {
      this.offset += PAGE;
      this.writeUrl(false);
      this.loadList();
    });
    $("scrubber").addEventListener("input", (e) => this.goTo(Number(e.target.value)));
    $("timeline").addEventListener("click", (e) => {
      const rect = e.currentTarget.getBoundingClientRect();
      const last = this.steps[this.steps.length - 1]?.t ?? 0;
      this.goTo(Math.round(((e.clientX - rect.left - 8) / Math.max(1, rect.width - 16)) * last));
    });
    window.addEventListener("popstate", () => {
      const params = new URLSearchParams(location.search);
      const id = Number(params.get("sortie"));
      const t = Number(params.get("t") ?? 0);
      if (id && this.sortie?.id === id) this.goTo(t);
      else if (id) this.openSortie(id, t);
    });
    window.addEventListener("resize", () => this.drawTimeline());
    document.addEventListener("keydown", (e) => {
      if (e.ctrlKey || e.metaKey || e.altKey) return;
      const target = e.target;
      if (target instanceof HTMLElement && target.closest("input, select, textarea")) return;
      if (!this.steps.length) return;
      const jump = e.shiftKey ? 10 : 1;
      const i = this.indexOfT(this.t);
      const at = (j) => this.steps[Math.max(0, Math.min(this.steps.length - 1, j))].t;
      if (e.key === "ArrowRight") this.goTo(at(i + jump));
      else if (e.key === "ArrowLeft") this.goTo(at(i - jump));
      else if (e.key === "Home") this.goTo(this.steps[0].t);
      else if (e.key === "End") this.goTo(this.steps[this.steps.length - 1].t);
      else if (e.key === "n") this.jumpIntervention(1);
      else if (e.key === "p") this.jumpIntervention(-1);
      else if (e.key === "q" || e.key === "Q") {
        const to = nextQuery(this.steps, i, e.key === "q" ? 1 : -1);
        if (to !== null) this.goTo(to);
      }
      else if (e.key === "m") {
        this.fpv.toggleMask();
        const step = this.steps[i];
        if (step) this.renderFrames(step);
      } else return;
      e.preventDefault();
    });
  }
}

/** "12-15 12:04": enough to tell sorties apart in a narrow list (full time on hover). */
function shortTime(iso) {
  const full = formatTime(iso);
  return full ? full.slice(5, 16) : "";
}

function fmt(v) {
  return typeof v === "number" ? (Number.isInteger(v) ? String(v) : v.toFixed(3)) : "—";
}

async function main() {
  const user = await requireRole(["annotator", "admin", "overseer"], "annotator");
  if (!user) return;
  const page = new Annotator(user);
  window.sparAnnotator = page; // for the browser tests: read-only use
  await page.start();
}

main().catch((err) => showError(err, "annotator page"));
