// The overseer's page. Without ?sortie= it lists sorties and creates one
// (overseer_picker.js); with ?sortie=ID it flies that sortie (overseer_flight.js): live
// FPV + mask, the proposal per branch, the override pad (compose with keys, Enter sends),
// approve (space), e-stop (Escape), the veto countdown, stats chart, link state, and the
// 3-D map beside it; on a MAVLink vehicle also its telemetry and the take-off / land
// commands (vehicle_panel.js).
import { api, requireRole, showError } from "./api.js";
import { FlightView } from "./overseer_flight.js";
import { showPicker } from "./overseer_picker.js";

async function main() {
  const user = await requireRole(["overseer", "admin"], "overseer");
  if (!user) return;
  let consoleInfo = {};
  try {
    consoleInfo = await api("/api/console");
  } catch (err) {
    showError(err, "console settings");
  }
  const raw = new URLSearchParams(location.search).get("sortie");
  if (raw === null) {
    await showPicker(consoleInfo);
    return;
  }
  const id = Number(raw);
  if (!Number.isInteger(id) || id < 1) {
    showError(`"${raw}" is not a sortie id`, "address");
    await showPicker(consoleInfo);
    return;
  }
  document.title = `SPAR · sortie ${id}`;
  const view = new FlightView(id, user, consoleInfo);
  window.sparFlight = view; // for the browser tests and the curious: read-only use
  await view.open();
}

main().catch((err) => showError(err, "overseer page"));
