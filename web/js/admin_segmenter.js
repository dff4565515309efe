// The admin page's water-segmenter section: the OpenCV segmenter's parameters for new
// sorties on real video (GET / PUT /api/segmenter, POST /api/segmenter/reset). Each row
// shows the value, its allowed range and what it does; Save sends only what changed and
// shows the server's reason when a value is refused. A sortie keeps the values it was
// created with (its details show them), so a change reaches the next sortie only.
import { api, currentUser, el, showError } from "./api.js";

const $ = (id) => document.getElementById(id);

class SegmenterForm {
  constructor() {
    this.current = null; // the last GET / PUT answer
  }

  async start() {
    $("seg-form").addEventListener("submit", (e) => this.save(e));
    $("seg-reset").addEventListener("click", () => this.reset());
    $("seg-form").addEventListener("input", () => this.markChanged());
    await this.load();
  }

  async load() {
    try {
      this.show(await api("/api/segmenter"));
    } catch (err) {
      showError(err, "segmenter");
    }
  }

  show(answer) {
    this.current = answer;
    const rows = Object.entries(answer.fields).map(([name, f]) => {
      const input = el("input", {
        id: `seg-${name}`,
        name,
        type: "number",
        min: String(f.min),
        max: String(f.max),
        step: f.integer ? "1" : "0.5",
        required: true,
        value: String(answer.params[name]),
        "aria-describedby": `seg-${name}-help`,
      });
      const fallback = answer.defaults[name];
      const note = fallback === answer.params[name] ? "" : ` · environment: ${fallback}`;
      return el("tr", {},
        el("th", {}, el("label", { for: `seg-${name}`, text: name })),
        el("td", {}, input),
        el("td", { class: "num muted", text: `${f.min}–${f.max}` }),
        el("td", { id: `seg-${name}-help`, class: "muted", text: `${f.help}${note}` }));
    });
    $("seg-table").querySelector("tbody").replaceChildren(...rows);
    $("seg-source").textContent = answer.source === "admin" ? "set here (kept in the data directory)" : "from the environment (SPAR_SEGMENTER_PARAMS or the defaults)";
    this.markChanged();
  }

  /** The fields whose input differs from the current value: {name: number}. */
  changes() {
    const out = {};
    for (const name of Object.keys(this.current?.fields ?? {})) {
      const raw = $(`seg-${name}`).value.trim();
      const value = Number(raw);
      if (raw !== "" && value !== this.current.params[name]) out[name] = value; // the server checks types
    }
    return out;
  }

  markChanged() {
    const n = Object.keys(this.changes()).length;
    $("seg-save").disabled = n === 0;
    $("seg-save").textContent = n ? `Save ${n} change${n > 1 ? "s" : ""}` : "Save";
  }

  say(text, bad = false) {
    const status = $("seg-status");
    status.textContent = text;
    status.classList.toggle("warn-text", bad);
  }

  async save(event) {
    event.preventDefault();
    const body = this.changes();
    if (!Object.keys(body).length) return;
    for (const [name, value] of Object.entries(body)) {
      if (!Number.isFinite(value)) {
        this.say(`${name}: not a number`, true);
        return;
      }
    }
    try {
      this.show(await api("/api/segmenter", { method: "PUT", body }));
      this.say(`saved: ${Object.entries(body).map(([k, v]) => `${k} ${v}`).join(", ")} — new sorties fly with these`);
    } catch (err) {
      this.say(`refused: ${err.detail ?? err.message}`, true);
      showError(err, "segmenter");
    }
  }

  async reset() {
    try {
      this.show(await api("/api/segmenter/reset", { method: "POST" }));
      this.say("back to the environment's values");
    } catch (err) {
      showError(err, "segmenter reset");
    }
  }
}

async function main() {
  const user = await currentUser();
  if (user.role !== "admin") return; // admin.js says so and leads elsewhere
  await new SegmenterForm().start();
}

main().catch((err) => showError(err, "segmenter"));
