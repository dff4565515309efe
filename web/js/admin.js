// The admin page: checkpoints (lineage tree, stored gate reports, promote — past a
// failed gate only with a written reason — and roll back), retrain jobs with their live
// progress and loss curve (queue, cancel), the intervention rate per sortie and per
// checkpoint, users (create, change role, disable) and their API tokens.
import { api, el, formatTime, requireRole, showError } from "./api.js";
import { lossCurve, rateCharts } from "./admin_charts.js";
import { gateReport, gateWord, lineageTree } from "./admin_checkpoints.js";
import { OnlinePanel } from "./admin_online.js";

const $ = (id) => document.getElementById(id);
const ROLES = ["overseer", "annotator", "admin"];
// Jobs run in another process (spar worker): the page polls, quickly while one is in
// flight, slowly otherwise (online retrains appear without anyone asking here).
const BUSY_POLL_MS = 1000;
const IDLE_POLL_MS = 4000;

class AdminPage {
  constructor(user) {
    this.user = user;
    this.tokensUser = null;
    this.jobsBusy = false;
    this.checkpoints = [];
    this.activeId = null;
    this.selectedCheckpoint = null;
    this.pickedByHand = false;
    this.newestSeen = null;
    this.selectedJob = null; // null: follow the newest job
    this.jobs = [];
    this.rates = null;
  }

  async start() {
    $("user-form").addEventListener("submit", (e) => this.createUser(e));
    $("token-form").addEventListener("submit", (e) => this.issueToken(e));
    $("job-form").addEventListener("submit", (e) => this.queueJob(e));
    $("rollback").addEventListener("click", () => this.rollback());
    this.online = new OnlinePanel($("online-table").querySelector("tbody"), $("online-empty"));
    await Promise.all([this.loadUsers(), this.loadCheckpoints(), this.loadJobs(), this.loadRates(), this.online.load()]);
    this.poll();
  }

  poll(tick = 0) {
    setTimeout(async () => {
      await this.loadJobs();
      if (tick % 5 === 4) await this.loadRates(); // sorties fly on while the page is open
      if (tick % 3 === 2) await this.online.load(); // sorties start and end meanwhile
      this.poll(tick + 1);
    }, this.jobsBusy ? BUSY_POLL_MS : IDLE_POLL_MS);
  }

  // ---- retrain jobs

  async loadJobs() {
    let jobs;
    try {
      jobs = await api("/api/jobs", { query: { limit: 20 } });
    } catch (err) {
      showError(err, "jobs");
      return;
    }
    const before = new Map(this.jobs.map((j) => [j.id, j.status]));
    const wasBusy = this.jobsBusy;
    this.jobs = jobs;
    this.jobsBusy = jobs.some((j) => j.status === "queued" || j.status === "running");
    $("jobs-table").querySelector("tbody").replaceChildren(...jobs.map((j) => this.jobRow(j)));
    this.drawCurve();
    // A job that finished may have made a checkpoint, promoted it, or flown steps since.
    const finished = jobs.some((j) => before.has(j.id) && before.get(j.id) !== j.status && !["queued", "running"].includes(j.status));
    if ((wasBusy && !this.jobsBusy) || finished) await Promise.all([this.loadCheckpoints(), this.loadRates()]);
  }

  followedJob() {
    if (this.selectedJob !== null) return this.jobs.find((j) => j.id === this.selectedJob) ?? null;
    return this.jobs[0] ?? null;
  }

  drawCurve() {
    const job = this.followedJob();
    if (!job) return;
    const epochs = job.detail?.epochs ?? [];
    const of = job.detail?.of ?? job.config?.retrain?.epochs ?? epochs.length;
    $("job-curve-title").textContent = `Loss curve · job ${job.id} (${job.status}${job.detail?.stage ? `, ${job.detail.stage}` : ""})`;
    $("job-curve").replaceChildren(lossCurve(epochs, of));
  }

  jobRow(j) {
    const pct = Math.round((j.progress ?? 0) * 100);
    const tone = { failed: "hold", cancelled: "hold", succeeded: "ok" }[j.status] ?? "";
    const inRetrain = j.detail?.stage === "retrain" && j.detail?.epoch;
    const stage = j.detail?.stage ? `${j.detail.stage}${inRetrain ? ` epoch ${j.detail.epoch}/${j.detail.of}` : ""}` : "";
    const gate = j.detail?.gate_passed === true ? " · gate passed" : j.detail?.gate_passed === false ? " · gate FAILED" : "";
    const active = j.status === "queued" || j.status === "running";
    const followed = this.followedJob()?.id === j.id;
    return el("tr", {
      dataset: { id: String(j.id) },
      class: followed ? "selected" : null,
      title: "show this job's loss curve",
      onclick: (e) => {
        if (e.target.closest("button")) return;
        this.selectedJob = j.id;
        this.loadJobs();
      },
    },
      el("td", { class: "num", text: j.id }),
      el("td", {}, el("span", { class: `badge ${tone}`, text: j.status })),
      el("td", { text: j.method ?? "default" }),
      el("td", { text: (j.sortie_ids ?? []).join(", ") }),
      el("td", { class: "nowrap" }, el("progress", { max: "100", value: String(pct), "aria-label": `job ${j.id} progress` }), ` ${pct} %`),
      el("td", { text: `${j.error ?? j.detail?.noop_reason ?? stage}${gate}` }),
      el("td", { class: "num" }, j.result_checkpoint_id
        ? el("button", { type: "button", text: `ckpt ${j.result_checkpoint_id}`, onclick: () => this.selectCheckpoint(j.result_checkpoint_id) })
        : "—"),
      el("td", { class: "when", title: formatTime(j.created_at), text: formatTime(j.created_at).slice(11) }),
      el("td", {}, active ? el("button", { type: "button", text: "Cancel", onclick: () => this.cancelJob(j) }) : ""));
  }

  async queueJob(event) {
    event.preventDefault();
    const form = event.currentTarget;
    const ids = String($("nj-sorties").value).split(/[\s,]+/).filter(Boolean).map(Number);
    if (!ids.length || ids.some((n) => !Number.isInteger(n) || n < 1)) {
      showError("sortie ids are whole numbers, separated by commas", "retrain");
      return;
    }
    const body = { sortie_ids: ids, method: $("nj-method").value || null };
    const parent = String($("nj-parent").value).trim();
    if (parent) {
      if (!/^[0-9]+$/.test(parent) || Number(parent) < 1) {
        showError("the parent is a checkpoint id (a whole number), or empty for the active one", "retrain");
        return;
      }
      body.parent_id = Number(parent);
    }
    const hyper = String($("nj-hyper").value).trim();
    if (hyper) {
      let parsed;
      try {
        parsed = JSON.parse(hyper);
      } catch (err) {
        showError(`hyperparameters are a JSON object, e.g. {"epochs": 5}: ${err.message}`, "retrain");
        return;
      }
      if (parsed === null || typeof parsed !== "object" || Array.isArray(parsed)) {
        showError('hyperparameters are a JSON object, e.g. {"epochs": 5}', "retrain");
        return;
      }
      body.hyperparams = parsed;
    }
    try {
      const job = await api("/api/jobs", { method: "POST", body });
      form.reset();
      this.selectedJob = job.id;
      await this.loadJobs();
    } catch (err) {
      showError(err, "retrain");
    }
  }

  async cancelJob(j) {
    try {
      await api(`/api/jobs/${j.id}/cancel`, { method: "POST" });
    } catch (err) {
      showError(err, `cancel job ${j.id}`);
    }
    await this.loadJobs();
  }

  // ---- promote, roll back

  async promote(id, reason = null) {
    try {
      await api(`/api/checkpoints/${id}/promote`, { method: "POST", body: { reason } });
      $("f-where").textContent = `checkpoint ${id} is active`;
    } catch (err) {
      showError(err, `promote checkpoint ${id}`);
    }
    await this.loadCheckpoints();
  }

  async rollback(to = null) {
    try {
      const back = await api("/api/checkpoints/rollback", { method: "POST", body: { to } });
      $("f-where").textContent = `checkpoint ${back.id} is active again`;
    } catch (err) {
      showError(err, "roll back");
    }
    await this.loadCheckpoints();
  }

  /** The buttons under a gate report: what this checkpoint can become, and what it takes. */
  promoteBox(c) {
    if (c.id === this.activeId) {
      return el("div", { class: "promote-box" }, el("span", { class: "muted", text: "Active: new sorties fly it and live ones swapped to it." }));
    }
    if (c.promoted_at) { // flew before: going back to it is a rollback, the gate is not asked again
      return el("div", { class: "promote-box" },
        el("button", { type: "button", dataset: { testid: "rollback-to" }, text: `Roll back to checkpoint ${c.id}`, onclick: () => this.rollback(c.id) }),
        el("span", { class: "muted", text: `it was active from ${formatTime(c.promoted_at)}` }));
    }
    if (c.gate_passed === true || c.parent_id === null) {
      return el("div", { class: "promote-box" },
        el("button", { type: "button", id: "promote-selected", text: `Promote checkpoint ${c.id}`, onclick: () => this.promote(c.id) }),
        el("span", { class: "muted", text: c.parent_id === null ? "a root checkpoint: no gate applies" : "the gate passed" }));
    }
    const reason = el("textarea", {
      id: "promote-reason",
      maxlength: "2000",
      placeholder: "why these weights should fly although the gate did not pass (audited)",
      "aria-label": "reason for promoting past the gate",
    });
    const button = el("button", { type: "button", id: "promote-override", disabled: true, text: `Promote past the gate` });
    reason.addEventListener("input", () => (button.disabled = !reason.value.trim()));
    button.addEventListener("click", () => this.promote(c.id, reason.value.trim()));
    const why = c.gate_passed === false ? "The gate FAILED for this checkpoint." : "The gate has not run on this checkpoint.";
    return el("div", { class: "promote-box" },
      el("p", { class: "warn", text: `${why} Promoting it anyway needs a written reason, which is audited.` }),
      reason, button);
  }

  // ---- users

  async loadUsers() {
    let users;
    try {
      users = await api("/api/users");
    } catch (err) {
      showError(err, "users");
      return;
    }
    const body = $("users-table").querySelector("tbody");
    body.replaceChildren(...users.map((u) => this.userRow(u)));
  }

  userRow(u) {
    const role = el("select", {
      "aria-label": `role of ${u.username}`,
      dataset: { testid: `role-${u.username}` },
      onchange: (e) => this.patchUser(u, { role: e.target.value }),
    }, ...ROLES.map((r) => el("option", { value: r, text: r, selected: r === u.role })));
    const disabled = Boolean(u.disabled);
    const toggle = el("button", {
      type: "button",
      dataset: { testid: `toggle-${u.username}` },
      text: disabled ? "Enable" : "Disable",
      onclick: () => this.patchUser(u, { disabled: !disabled }),
    });
    const tokens = el("button", { type: "button", text: "tokens", onclick: () => this.showTokens(u) });
    return el("tr", { dataset: { id: String(u.id) } },
      el("td", { class: "num", text: u.id }),
      el("td", { text: u.username }),
      el("td", {}, role),
      el("td", {}, el("span", { class: `badge ${disabled ? "hold" : "ok"}`, text: disabled ? "disabled" : "active" })),
      el("td", {}, toggle, " ", tokens));
  }

  async patchUser(u, change) {
    try {
      await api(`/api/users/${u.id}`, { method: "PATCH", body: change });
    } catch (err) {
      showError(err, `user ${u.username}`);
    }
    await this.loadUsers(); // show what the server holds, whether or not the change went through
  }

  async createUser(event) {
    event.preventDefault();
    const form = event.currentTarget;
    const data = new FormData(form);
    try {
      await api("/api/users", {
        method: "POST",
        body: { username: String(data.get("username")).trim(), role: data.get("role"), password: data.get("password") },
      });
      form.reset();
      await this.loadUsers();
    } catch (err) {
      showError(err, "create user");
    }
  }

  // ---- tokens

  async showTokens(u) {
    this.tokensUser = u;
    $("tokens-for").textContent = `of ${u.username}`;
    $("tokens-hint").hidden = true;
    $("tokens-body").hidden = false;
    $("token-once").hidden = true;
    await this.loadTokens();
  }

  async loadTokens() {
    const u = this.tokensUser;
    let tokens;
    try {
      tokens = await api(`/api/users/${u.id}/tokens`);
    } catch (err) {
      showError(err, "tokens");
      return;
    }
    const body = $("tokens-table").querySelector("tbody");
    body.replaceChildren(
      ...tokens.map((t) => {
        const revoked = Boolean(t.revoked_at ?? t.revoked);
        return el("tr", { dataset: { id: String(t.id) } },
          el("td", { class: "num", text: t.id }),
          el("td", { text: t.name ?? "" }),
          el("td", { text: formatTime(t.created_at) }),
          el("td", { text: formatTime(t.last_used_at) || "—" }),
          el("td", {}, el("span", { class: `badge ${revoked ? "hold" : "ok"}`, text: revoked ? "revoked" : "valid" })),
          el("td", {}, revoked ? "" : el("button", { type: "button", text: "Revoke", onclick: () => this.revoke(t) })));
      }),
    );
  }

  async issueToken(event) {
    event.preventDefault();
    const form = event.currentTarget;
    const name = String(new FormData(form).get("name")).trim();
    try {
      const issued = await api(`/api/users/${this.tokensUser.id}/tokens`, { method: "POST", body: { name } });
      form.reset();
      const box = $("token-once");
      box.replaceChildren(
        el("div", { text: `New token “${name}” for ${this.tokensUser.username}. It is shown this once: copy it now.` }),
        el("div", { dataset: { testid: "new-token" }, text: issued.token }),
      );
      box.hidden = false;
      await this.loadTokens();
    } catch (err) {
      showError(err, "issue token");
    }
  }

  async revoke(t) {
    try {
      await api(`/api/tokens/${t.id}`, { method: "DELETE" });
    } catch (err) {
      showError(err, `revoke token ${t.id}`);
    }
    $("token-once").hidden = true;
    await this.loadTokens();
  }

  // ---- checkpoints

  async loadCheckpoints() {
    let list;
    let active = null;
    try {
      [list, active] = await Promise.all([
        api("/api/checkpoints"),
        api("/api/checkpoints/active").catch((err) => (err.status === 404 ? null : Promise.reject(err))),
      ]);
    } catch (err) {
      showError(err, "checkpoints");
      return;
    }
    this.checkpoints = list;
    this.activeId = active ? active.id : null;
    const body = $("ckpt-table").querySelector("tbody");
    body.replaceChildren(
      ...list.map((c) => {
        const isActive = this.activeId === c.id;
        const needsReason = !isActive && !c.promoted_at && c.parent_id !== null && c.gate_passed !== true;
        return el("tr", { dataset: { id: String(c.id) }, "aria-current": isActive ? "true" : null },
          el("td", { class: "num", text: c.id }),
          el("td", { class: "num", text: c.parent_id ?? "—" }),
          el("td", { text: c.method }),
          el("td", {}, isActive ? el("span", { class: "badge ok", text: "ACTIVE" }) : "", ` ${c.status}`),
          el("td", { class: "mono", title: c.sha256, text: (c.sha256 ?? "").slice(0, 12) }),
          el("td", { text: formatTime(c.created_at) }),
          el("td", { text: formatTime(c.promoted_at) || "—" }),
          el("td", { text: gateWord(c) }),
          el("td", {},
            el("button", { type: "button", text: "Report", onclick: () => this.selectCheckpoint(c.id) }), " ",
            isActive ? "" : el("button", {
              type: "button",
              text: needsReason ? "Promote…" : "Promote",
              title: needsReason ? "the gate did not pass: a written reason is needed (opens the report)" : null,
              onclick: () => (needsReason ? this.selectCheckpoint(c.id, true) : this.promote(c.id)),
            })));
      }),
    );
    // Show the newest checkpoint's report (usually the candidate an admin came to judge),
    // and move to a newer one when it appears, unless someone chose one by hand.
    const newest = list.length ? list[0].id : null;
    if (newest !== null && (this.selectedCheckpoint === null || (!this.pickedByHand && newest !== this.newestSeen))) {
      this.selectedCheckpoint = newest;
    }
    this.newestSeen = newest;
    this.drawLineage();
    this.drawRates(); // the active checkpoint's bar is marked
    if (this.selectedCheckpoint !== null) await this.showReport(this.selectedCheckpoint);
  }

  drawLineage() {
    $("lineage").replaceChildren(
      this.checkpoints.length
        ? lineageTree(this.checkpoints, this.activeId, this.selectedCheckpoint, (id) => this.selectCheckpoint(id))
        : el("p", { class: "muted", text: "No checkpoint registered yet." }));
  }

  async selectCheckpoint(id, focusReason = false) {
    this.selectedCheckpoint = id;
    this.pickedByHand = true;
    this.drawLineage();
    await this.showReport(id);
    $("gate-report").scrollIntoView({ block: "nearest" });
    if (focusReason) $("promote-reason")?.focus();
  }

  async showReport(id) {
    let detail;
    try {
      detail = await api(`/api/checkpoints/${id}`);
    } catch (err) {
      showError(err, `checkpoint ${id}`);
      return;
    }
    if (this.selectedCheckpoint !== id) return; // another one was chosen meanwhile
    // Keep a reason being typed when the page refreshes the report under it.
    const typed = $("promote-reason")?.value ?? "";
    $("gate-report").replaceChildren(gateReport(detail, this.activeId, this.promoteBox(detail)));
    const box = $("promote-reason");
    if (box && typed) {
      box.value = typed;
      $("promote-override").disabled = !typed.trim();
    }
  }

  // ---- intervention rate

  async loadRates() {
    let stats;
    try {
      stats = await api("/api/stats/interventions", { query: { sorties: 40 } });
    } catch (err) {
      showError(err, "intervention rate");
      return;
    }
    this.rates = stats;
    this.drawRates();
  }

  drawRates() {
    if (this.rates) $("rate-chart").replaceChildren(rateCharts(this.rates, this.activeId));
  }
}

async function main() {
  const user = await requireRole(["admin"], "admin");
  if (!user) return;
  await new AdminPage(user).start();
}

main().catch((err) => showError(err, "admin page"));
