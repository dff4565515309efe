// The admin page: users (create, change role, disable), their API tokens (issue, shown
// once; revoke, immediate) and the checkpoints with the active one marked.
import { api, el, formatTime, requireRole, showError } from "./api.js";

const $ = (id) => document.getElementById(id);
const ROLES = ["overseer", "annotator", "admin"];

class AdminPage {
  constructor(user) {
    this.user = user;
    this.tokensUser = null;
  }

  async start() {
    $("user-form").addEventListener("submit", (e) => this.createUser(e));
    $("token-form").addEventListener("submit", (e) => this.issueToken(e));
    await Promise.all([this.loadUsers(), this.loadCheckpoints()]);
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
          el("td", { class: "mono", text: metricsText(c.metrics) }));
      }),
    );
  }
}

/** A short one-line view of a checkpoint's metrics object (numbers rounded). */
function metricsText(metrics) {
  if (!metrics || typeof metrics !== "object") return "—";
  const parts = Object.entries(metrics)
    .filter(([, v]) => typeof v === "number" || typeof v === "string")
    .slice(0, 5)
    .map(([k, v]) => `${k}=${typeof v === "number" ? +v.toFixed(3) : v}`);
  return parts.length ? parts.join(" ") : "—";
}

async function main() {
  const user = await requireRole(["admin"], "admin");
  if (!user) return;
  await new AdminPage(user).start();
}

main().catch((err) => showError(err, "admin page"));
