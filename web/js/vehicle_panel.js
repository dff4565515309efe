// The MAVLink vehicle's panel on the overseer page: live telemetry (position, attitude,
// battery, GPS fix and satellites, flight mode, armed, link health), the take-off and
// land commands (admin, or the overseer in control), and why a take-off is refused.
// The server streams a `telemetry` message about four times a second over the sortie's
// WebSocket; GET /api/sorties/{id}/vehicle gives the same on load.
import { api, el, showError } from "./api.js";

const $ = (id) => document.getElementById(id);
const STALE_MS = 2000; // no telemetry for this long: the panel says so

function num(value, digits = 1, unit = "") {
  return typeof value === "number" && Number.isFinite(value) ? `${value.toFixed(digits)}${unit}` : "—";
}

export class VehiclePanel {
  /** `canCommand()` says whether this user may take off / land now. */
  constructor(sortieId, { canCommand, say, onChange }) {
    this.id = sortieId;
    this.canCommand = canCommand;
    this.say = say;
    this.onChange = onChange;
    this.status = null; // the last telemetry message
    this.receivedAt = 0;
    this.pending = null; // "takeoff" | "land" while the request runs
    this.root = $("vehicle-panel");
  }

  async open() {
    this.root.hidden = false;
    $("btn-takeoff").addEventListener("click", (e) => {
      e.currentTarget.blur();
      this.command("takeoff");
    });
    $("btn-land").addEventListener("click", (e) => {
      e.currentTarget.blur();
      this.command("land");
    });
    setInterval(() => this.render(), 500); // the staleness note
    try {
      this.update(await api(`/api/sorties/${this.id}/vehicle`));
    } catch (err) {
      if (err.status !== 409) showError(err, "vehicle telemetry"); // 409: the sortie ended
    }
  }

  /** Airborne (took off and still in the air): start and resume need it. */
  get airborne() {
    return Boolean(this.status?.airborne);
  }

  update(status) {
    this.status = status;
    this.receivedAt = performance.now();
    this.render();
  }

  async command(name) {
    if (this.pending) return;
    this.pending = name;
    this.say(name === "takeoff" ? "taking off: pre-flight checks, arming, climbing…" : "landing…");
    this.render();
    try {
      this.update(await api(`/api/sorties/${this.id}/${name}`, { method: "POST" }));
      this.say(name === "takeoff" ? "airborne: hovering at the take-off altitude; Start (or Resume) flies the steps" : "landing where it is; the sortie is paused");
    } catch (err) {
      showError(err, name === "takeoff" ? "take-off refused" : "landing refused");
      this.say(`${name === "takeoff" ? "take-off" : "landing"} refused: ${err.detail ?? err.message}`, true);
    } finally {
      this.pending = null;
      this.render();
      this.onChange();
    }
  }

  render(sortieState) {
    if (sortieState !== undefined) this.sortieState = sortieState;
    const s = this.status;
    const ended = this.sortieState === "ended";
    const may = this.canCommand() && !ended && !this.pending && !s?.busy;
    const problems = s?.preflight ?? [];
    $("btn-takeoff").disabled = !may || !s || s.airborne || s.in_air || problems.length > 0;
    $("btn-land").disabled = !may || !s || !(s.airborne || s.in_air); // also a landing an e-stop stopped
    $("btn-takeoff").textContent = this.pending === "takeoff" ? "Taking off…" : "Take off";
    $("btn-land").textContent = this.pending === "land" ? "Landing…" : "Land";
    const stale = s && performance.now() - this.receivedAt > STALE_MS;
    const link = !s ? ["no telemetry yet", "hold"] : stale ? ["telemetry stale", "lost"] : s.link_alive ? [`link ok (${num(s.heartbeat_age_s, 1, " s")})`, "ok"] : [`NO HEARTBEAT ${num(s.heartbeat_age_s, 0, " s")}`, "lost"];
    const flying = !s ? "—" : s.airborne ? "airborne" : s.in_air ? "in the air" : "on the ground";
    const gpsOk = s && s.gps_fix === "3d" && s.satellites >= s.min_satellites;
    const battery = s?.battery_pct;
    const p = s?.pose;
    const cells = [
      ["state", el("span", { class: `badge ${s?.airborne ? "ok" : ""}`, dataset: { testid: "flying" }, text: flying })],
      ["link", el("span", { class: `badge ${link[1]}`, dataset: { testid: "vehicle-link" }, text: link[0] })],
      ["mode", el("span", { dataset: { testid: "flight-mode" }, text: s ? `${s.flight_mode}${s.armed ? " · armed" : " · disarmed"}` : "—" })],
      ["GPS", el("span", { class: gpsOk ? "" : "warn-text", dataset: { testid: "gps" }, text: s ? `${s.gps_fix} · ${s.satellites} sats (min ${s.min_satellites})` : "—" })],
      ["battery", el("span", { class: typeof battery === "number" && battery < 30 ? "warn-text" : "", text: s ? `${num(battery, 0, " %")} · ${num(s.battery_v, 1, " V")}` : "—" })],
      ["local", el("span", { class: "num", dataset: { testid: "position" }, text: p ? `x ${num(p.x)} · y ${num(p.y)} · z ${num(p.z)} m` : "—" })],
      ["position", el("span", { class: "num", text: s ? `${num(s.lat_deg, 6)}, ${num(s.lon_deg, 6)} · ${num(s.rel_alt_m, 1, " m")}` : "—" })],
      ["attitude", el("span", { class: "num", text: s ? `roll ${num(s.roll_deg)}° · pitch ${num(s.pitch_deg)}° · yaw ${num(s.yaw_deg)}°` : "—" })],
    ];
    $("vehicle-telemetry").replaceChildren(...cells.flatMap(([k, v]) => [el("dt", { text: k }), el("dd", {}, v)]));
    const note = $("preflight-note");
    if (!s || s.airborne || ended) {
      note.textContent = "";
    } else if (problems.length) {
      note.textContent = `take-off refused until: ${problems.join("; ")}`;
      note.className = "preflight warn-text";
    } else if (!this.canCommand()) {
      note.textContent = "pre-flight checks pass; take control to take off";
      note.className = "preflight muted";
    } else {
      note.textContent = "pre-flight checks pass: ready to take off";
      note.className = "preflight muted";
    }
  }
}
