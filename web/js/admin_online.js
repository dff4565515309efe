// The admin page's online-mode panel: every live sortie, and whether it retrains the
// product default every N steps with new interventions (POST/GET /api/sorties/{id}/online;
// fast gate, promoted when it passes). The jobs it queues show in the jobs table.
import { api, el, showError } from "./api.js";

const DEFAULT_EVERY = 10; // server.online.DEFAULT_EVERY

export class OnlinePanel {
  constructor(body, empty) {
    this.body = body;
    this.empty = empty;
    this.busy = false;
  }

  async load() {
    if (this.busy) return; // a slow server: one refresh at a time
    this.busy = true;
    try {
      const page = await api("/api/sorties", { query: { live: "true", limit: 20 } });
      const states = await Promise.all(page.items.map((s) =>
        api(`/api/sorties/${s.id}/online`).catch((err) => (err.status === 404 ? null : Promise.reject(err)))));
      const rows = page.items.map((s, i) => (states[i] ? this.row(s, states[i]) : null)).filter(Boolean);
      this.body.replaceChildren(...rows);
      this.empty.hidden = rows.length > 0;
    } catch (err) {
      showError(err, "online mode");
    } finally {
      this.busy = false;
    }
  }

  row(s, online) {
    const every = el("input", {
      type: "number", min: "1", max: "10000", value: String(online.every ?? DEFAULT_EVERY),
      "aria-label": `retrain sortie ${s.id} every how many steps`, dataset: { testid: `online-every-${s.id}` },
    });
    const toggle = el("button", {
      type: "button",
      dataset: { testid: `online-toggle-${s.id}` },
      text: online.enabled ? "Turn off" : "Turn on",
      onclick: () => this.set(s.id, !online.enabled, every.value),
    });
    return el("tr", { dataset: { id: String(s.id) } },
      el("td", { class: "num", text: s.id }),
      el("td", { text: `${s.preset ?? s.vehicle ?? ""} · ${s.state}` }),
      el("td", { class: "num", text: s.checkpoint_id ?? "—" }),
      el("td", { class: "num", text: `${s.steps} steps, ${s.interventions} interventions` }),
      el("td", {}, el("span", {
        class: `badge ${online.enabled ? "ok" : ""}`,
        dataset: { testid: `online-state-${s.id}` },
        text: online.enabled ? `ON every ${online.every}` : "off",
      })),
      el("td", { text: online.jobs.length ? `jobs ${online.jobs.join(", ")}` : "no retrain yet" }),
      el("td", { class: "nowrap" }, every, " ", toggle));
  }

  async set(sortieId, enabled, everyText) {
    const every = Number(everyText);
    if (enabled && (!Number.isInteger(every) || every < 1 || every > 10000)) {
      showError("N is a whole number of steps, 1 to 10000", `online mode of sortie ${sortieId}`);
      return;
    }
    try {
      await api(`/api/sorties/${sortieId}/online`, { method: "POST", body: enabled ? { enabled, every } : { enabled } });
    } catch (err) {
      showError(err, `online mode of sortie ${sortieId}`);
    }
    await this.load();
  }
}
