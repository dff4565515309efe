// The admin page: users (create, change role, disable), their API tokens (issue, shown
// once; revoke, immediate), the checkpoints with the active one marked (promote, roll
// back) and retrain jobs with their live progress (queue, cancel).
import { api, el, formatTime, requireRole, showError } from "./api.js";

const $ = (id) => document.getElementById(id);
const ROLES = ["overseer", "annotator", "admin"];

class AdminPage {
  constructor(user) {
    this.user = user;
    this.tokensUser = null;
    this.jobsBusy = false;
  }

  async start() {
    $("user-form").addEventListener("submit", (e) => this.createUser(e));
    $("token-form").addEventListener("submit", (e) => this.issueToken(e));
    $("job-form").addEventListener("submit", (e) => this.queueJob(e));
    $("rollback").addEventListener("click", () => this.rollback());
    await Promise.all([this.loadUsers(), this.loadCheckpoints(), this.loadJobs()]);
    // Live progress: poll while a job is queued or running (jobs run in another process).
    setInterval(() => {
      if (this.jobsBusy) this.loadJobs();
    }, 2000);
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
    const wasBusy = this.jobsBusy;
    this.jobsBusy = jobs.some((j) => j.status === "queued" || j.status === "running");
    $("jobs-table").querySelector("tbody").replaceChildren(...jobs.map((j) => this.jobRow(j)));
    if (wasBusy && !this.jobsBusy) this.loadCheckpoints(); // a finished job may have made one
  }

  jobRow(j) {
    const pct = Math.round((j.progress ?? 0) * 100);
    const tone = { failed: "hold", cancelled: "hold", succeeded: "ok" }[j.status] ?? "";
    const stage = j.detail?.stage ? `${j.detail.stage}${j.detail.epoch ? ` ${j.detail.epoch}/${j.detail.of}` : ""}` : "";
    const active = j.status === "queued" || j.status === "running";
    return el("tr", { dataset: { id: String(j.id) } },
      el("td", { class: "num", text: j.id }),
      el("td", {}, el("span", { class: `badge ${tone}`, text: j.status })),
      el("td", { text: j.method ?? "default" }),
      el("td", { text: (j.sortie_ids ?? []).join(", ") }),
      el("td", {}, el("progress", { max: "100", value: String(pct), "aria-label": `job ${j.id} progress` }), ` ${pct} %`),
      el("td", { text: j.error ?? j.detail?.noop_reason ?? stage }),
      el("td", { class: "num", text: j.result_checkpoint_id ?? "—" }),
      el("td", { text: formatTime(j.created_at) }),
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
    try {
      await api("/api/jobs", { method: "POST", body: { sortie_ids: ids, method: $("nj-method").value || null } });
      form.reset();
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

  async promote(c) {
    try {
      await api(`/api/checkpoints/${c.id}/promote`, { method: "POST", body: { reason: null } });
    } catch (err) {
      showError(err, `promote checkpoint ${c.id}`);
    }
    await this.loadCheckpoints();
  }

  async rollback() {
    try {
      const back = await api("/api/checkpoints/rollback", { method: "POST", body: { to: null } });
      $("f-where").textContent = `checkpoint ${back.id} is active again`;
    } catch (err) {
      showError(err, "roll back");
    }
    await this.loadCheckpoints();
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
    const body = $("ckpt-table").querySelector("tbody");
    body.replaceChildren(
      ...list.map((c) => {
        const isActive = active && active.id === c.id;
        return el("tr", { dataset: { id: String(c.id) }, "aria-current": isActive ? "true" : null },
          el("td", { class: "num", text: c.id }),
          el("td", { class: "num", text: c.parent_id ?? "—" }),
          el("td", { text: c.method }),
          el("td", {}, isActive ? el("span", { class: "badge ok", text: "ACTIVE" }) : "", ` ${c.status}`),
          el("td", { class: "mono", title: c.sha256, text: (c.sha256 ?? "").slice(0, 12) }),
          el("td", { text: formatTime(c.created_at) }),
          el("td", { text: formatTime(c.promoted_at) || "—" }),
          el("td", { text: gateText(c) }),
          el("td", {}, isActive ? "" : el("button", { type: "button", text: "Promote", onclick: () => this.promote(c) })));
      }),
    );
  }
}

/** The validation gate's verdict in words, when the list carries it. */
function gateText(c) {
  if (c.gate_passed === true) return "passed";
  if (c.gate_passed === false) return "failed";
  return c.status === "candidate" ? "not gated yet" : "—";
}

async function main() {
  const user = await requireRole(["admin"], "admin");
  if (!user) return;
  await new AdminPage(user).start();
}

main().catch((err) => showError(err, "admin page"));
