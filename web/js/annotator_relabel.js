// The annotator's relabel form: a decision's corrected label, intervention flag, action
// and exclusion with the reason every relabel needs (POST /api/steps/{id}/relabels). On an
// asked step the action selects are the demonstrated motion (annotator_queries.js).
import { BRANCHES, BRANCH_LABELS, CHOICE_NAMES } from "./actions.js";
import { api, el, showError } from "./api.js";

const $ = (id) => document.getElementById(id);

/** The decision as it stands after relabels (the API's `effective`), or as recorded. */
export function effective(step) {
  return step.effective ?? { human_action: step.human_action, intervened: step.intervened, label: step.label, excluded: step.excluded, revision: 0 };
}

export class RelabelForm {
  /** `current()`: the open step with its detail, or null while another loads;
   *  `saved()`: called once a relabel is stored. */
  constructor(user, { current, saved }) {
    this.user = user;
    this.canRelabel = ["annotator", "admin"].includes(user.role);
    this.current = current;
    this.saved = saved;
    this.actionSelects = [];
  }

  build() {
    const box = $("rl-action");
    this.actionSelects = BRANCHES.map((name, b) => {
      const select = el("select", { "aria-label": `override ${name}`, dataset: { branch: String(b) } },
        ...CHOICE_NAMES[b].map((choice, c) => el("option", { value: String(c), text: `${BRANCH_LABELS[b]} ${choice}` })));
      box.append(select);
      return select;
    });
    $("rl-intervened").addEventListener("change", () => this.syncActionEnabled());
    $("relabel-form").addEventListener("submit", (e) => {
      e.preventDefault();
      this.save();
    });
    if (!this.canRelabel) {
      for (const node of $("relabel-form").querySelectorAll("input, select, button")) node.disabled = true;
      $("relabel-form").append(el("p", { class: "muted", text: `Only annotators and admins relabel; you are ${this.user.role}.` }));
    }
  }

  syncActionEnabled() {
    const on = ($("rl-intervened").checked || Boolean(this.current()?.query)) && this.canRelabel;
    for (const s of this.actionSelects) s.disabled = !on;
  }

  /** The form as the step's decision stands now. */
  fill(step) {
    const eff = effective(step);
    $("rl-intervened").checked = Boolean(eff.intervened);
    const action = eff.human_action ?? step.agent_action ?? [1, 1, 1, 1];
    this.actionSelects.forEach((s, b) => (s.value = String(action[b] ?? 1)));
    $("rl-label").value = String(eff.label ?? 0);
    $("rl-excluded").checked = Boolean(eff.excluded);
    $("rl-reason").value = "";
    this.syncActionEnabled();
  }

  async save() {
    const step = this.current();
    if (!step) return;
    const reason = $("rl-reason").value.trim();
    if (!reason) {
      showError("a relabel needs a reason", "relabel");
      $("rl-reason").focus();
      return;
    }
    const label = Number($("rl-label").value);
    if (!Number.isFinite(label)) {
      showError("the label must be a number", "relabel");
      return;
    }
    const intervened = $("rl-intervened").checked;
    const body = {
      intervened,
      human_action: intervened || step.query ? this.actionSelects.map((s) => Number(s.value)) : null,
      label,
      excluded: $("rl-excluded").checked,
      reason,
    };
    $("rl-save").disabled = true;
    try {
      await api(`/api/steps/${step.id}/relabels`, { method: "POST", body });
      await this.saved();
      $("rl-save").textContent = "Saved · save another";
    } catch (err) {
      showError(err, "relabel");
    } finally {
      $("rl-save").disabled = !this.canRelabel;
    }
  }
}
