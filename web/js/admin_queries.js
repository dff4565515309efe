// The admin page's query defaults: the rule, label budget and minimum gap a new sortie
// asks with when its creator gives none (GET / PUT /api/queries/defaults). The server
// checks the values and says why it refuses one; a sortie keeps the settings it was
// created with, so a change reaches the next sortie only.
import { api, currentUser, el, showError } from "./api.js";

const $ = (id) => document.getElementById(id);

function show(d) {
  $("qd-rule").replaceChildren(...d.rules.map((r) => el("option", { value: r, text: r, selected: r === d.rule })));
  $("qd-budget").value = String(d.label_budget);
  $("qd-gap").value = String(d.min_gap);
  $("qd-source").textContent = d.source === "admin" ? "set here (kept in the data directory)" : "built in (rule off: no queries)";
}

function say(text, bad = false) {
  $("qd-status").textContent = text;
  $("qd-status").classList.toggle("warn-text", bad);
}

async function save(event) {
  event.preventDefault();
  const body = {
    rule: $("qd-rule").value,
    label_budget: Number($("qd-budget").value),
    min_gap: Number($("qd-gap").value),
  };
  try {
    show(await api("/api/queries/defaults", { method: "PUT", body }));
    say(`saved: ${body.rule}, budget ${body.label_budget}, gap ${body.min_gap} — new sorties ask with these`);
  } catch (err) {
    say(`refused: ${err.detail ?? err.message}`, true);
    showError(err, "query defaults");
  }
}

async function main() {
  const user = await currentUser();
  if (user.role !== "admin") return; // admin.js says so and leads elsewhere
  $("qd-form").addEventListener("submit", save);
  show(await api("/api/queries/defaults"));
}

main().catch((err) => showError(err, "query defaults"));
