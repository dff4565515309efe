// The overseer page without ?sortie=: the list of sorties (live only, or all) and the
// form that creates one, which then opens its flight view.
import { api, el, formatTime, showError, sortiePlace } from "./api.js";
import { STATE_WORDS } from "./overseer_render.js";

const $ = (id) => document.getElementById(id);

/** Show the picker with the server's presets and modes (GET /api/console). */
export async function showPicker(consoleInfo) {
  $("picker").hidden = false;
  $("f-sortie").textContent = "overseer · pick or create a sortie";
  fillSelect($("c-preset"), consoleInfo.presets ?? ["easy", "medium", "hard"], "medium");
  fillSelect($("c-mode"), consoleInfo.modes ?? ["gate", "veto", "auto"], "gate");
  $("refresh-list").addEventListener("click", loadSortieList);
  $("live-only").addEventListener("change", loadSortieList);
  $("create-form").addEventListener("submit", createSortie);
  await Promise.all([loadSortieList(), loadQueryDefaults()]);
}

/** The create form's query fields start at the admin's defaults (GET /api/queries/defaults). */
async function loadQueryDefaults() {
  try {
    const d = await api("/api/queries/defaults");
    fillSelect($("c-rule"), d.rules, d.rule);
    $("c-budget").value = String(d.label_budget);
    $("c-gap").value = String(d.min_gap);
  } catch (err) {
    fillSelect($("c-rule"), ["off"], "off");
    showError(err, "query defaults");
  }
}

function fillSelect(select, values, preferred) {
  select.textContent = "";
  for (const value of values) select.append(el("option", { value, text: value, selected: value === preferred }));
}

async function loadSortieList() {
  const body = $("sortie-table").querySelector("tbody");
  try {
    const page = await api("/api/sorties", { query: { limit: 50, live: $("live-only").checked ? "true" : undefined } });
    body.textContent = "";
    for (const s of page.items) {
      const link = el("a", { href: `/overseer.html?sortie=${s.id}`, text: `sortie ${s.id}` });
      body.append(
        el("tr", {},
          el("td", {}, link),
          el("td", { text: STATE_WORDS[s.state] ?? s.state }),
          el("td", { text: s.mode }),
          el("td", { text: `${s.vehicle} ${sortiePlace(s)}` }),
          el("td", { class: "num", text: s.steps }),
          el("td", { class: "num", text: s.interventions }),
          el("td", { text: s.controller ?? "—" }),
          el("td", { text: formatTime(s.started_at) }),
        ),
      );
    }
    $("sortie-empty").hidden = page.items.length > 0;
  } catch (err) {
    showError(err, "list sorties");
  }
}

async function createSortie(event) {
  event.preventDefault();
  const form = event.currentTarget;
  const data = new FormData(form);
  const body = {
    preset: data.get("preset"),
    river_seed: Number(data.get("river_seed")),
    ic_seed: Number(data.get("ic_seed")),
    mode: data.get("mode"),
    veto_window_s: Number(data.get("veto_window_s")),
    decision_timeout_s: Number(data.get("decision_timeout_s")),
    step_hz: Number(data.get("step_hz")),
    queries: {
      rule: data.get("query_rule"),
      label_budget: Number(data.get("label_budget")),
      min_gap: Number(data.get("min_gap")),
    },
  };
  try {
    const sortie = await api("/api/sorties", { method: "POST", body });
    location.assign(`/overseer.html?sortie=${sortie.id}`);
  } catch (err) {
    showError(err, "create sortie");
  }
}
