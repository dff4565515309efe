"""An overseer flies a gate-mode sortie from the browser: creates it with the form,
starts it, approves 10 steps with the space bar and overrides 3 with the pad's buttons;
the store then holds exactly those 3 interventions, and the 3-D map beside the video
drew the trajectory with the overrides in red."""

from __future__ import annotations

import re

import numpy as np
import pytest
from playwright.sync_api import expect

from server.map import AGENT_RGB, OVERRIDE_RGB
from tests.web.conftest import OpenPage, create_sortie, steps_of, wait_for
from tests.web.console_pages import (
    override_with_pad,
    proposed_action,
    shoot,
    wait_executed,
    wait_open_step,
)
from tests.web.live_console import LiveConsole

pytestmark = pytest.mark.slow  # a real browser against a real server: seconds per test

# (t, action) for the three overrides; every other step of the first 13 is approved.
OVERRIDES = {
    3: [1, 0, 1, 1],
    7: [1, 1, 1, 0],
    11: [1, 2, 1, 1],
}  # yaw left, lateral left, yaw right
N_STEPS = 13


def test_fly_a_gate_sortie_with_the_keyboard_and_the_pad(
    pages: OpenPage, console: LiveConsole
) -> None:
    page = pages("olga", with_map=True)
    page.goto("/overseer.html")
    page.select_option("#c-preset", "medium")
    page.fill("#c-river", "7")
    page.fill("#c-ic", "0")
    page.select_option("#c-mode", "gate")
    page.click("#create-form button[type=submit]")
    page.wait_for_url("**/overseer.html?sortie=*")
    sortie_id = int(page.url.rsplit("=", 1)[1])
    expect(page.get_by_test_id("link")).to_have_text("link ok")
    expect(page.locator("#control-state")).to_contain_text("you control")
    expect(page.get_by_test_id("state")).to_have_text("READY")
    page.click("#btn-start")

    approved: dict[int, list[int]] = {}
    for t in range(N_STEPS):
        wait_open_step(page, t)
        if t in OVERRIDES:
            override_with_pad(page, OVERRIDES[t])
        else:
            approved[t] = proposed_action(page)
            page.keyboard.press("Space")
        wait_executed(page, t)
        if t == 3:
            shoot(page, "flight-after-first-override")
    expect(page.locator("#f-last")).to_contain_text(f"t={N_STEPS - 1} agent")
    shoot(page, "flight-13-steps")

    recorded = steps_of(console, "olga", sortie_id)["items"][:N_STEPS]
    assert [s["t"] for s in recorded] == list(range(N_STEPS))
    interventions = steps_of(console, "olga", sortie_id, intervened="true")["items"]
    assert {s["t"]: s["human_action"] for s in interventions} == OVERRIDES
    assert all(s["decided_by"] == "olga" and s["decision_source"] == "human" for s in recorded)
    for step in recorded:
        if step["t"] in approved:
            assert step["intervened"] is False
            assert step["agent_action"] == approved[step["t"]]
    sortie = console.call("olga", "GET", f"/api/sorties/{sortie_id}").json()
    assert sortie["interventions"] == len(OVERRIDES)

    # The map beside the video drew the same flight: 13 points, red exactly where overridden.
    expect(page.locator("#map")).to_have_attribute("src", "/map/")  # the console's origin
    expect(page.locator("#map-note")).to_be_hidden()  # the viser page loaded in the iframe
    map_server = console.state.map_server
    assert map_server is not None, "the console started without its 3-D map"
    track = map_server.sortie_scene(sortie_id).trajectory
    wait_for(lambda: track.n_points == N_STEPS, what=f"{N_STEPS} points on the map")
    colours = np.concatenate([track.colors_of(k) for k in range(len(track.chunk_names))])
    overridden = np.flatnonzero((colours == OVERRIDE_RGB).all(axis=1))
    assert overridden.tolist() == sorted(OVERRIDES)
    assert (colours == AGENT_RGB).all(axis=1).sum() == N_STEPS - len(OVERRIDES)

    # The chart plots what the server computed: 3 overrides in 13 steps, the same reward.
    last_point = page.evaluate("window.sparFlight.chart.points.at(-1)")
    assert last_point["t"] == N_STEPS - 1
    assert abs(last_point["rate"] - len(OVERRIDES) / N_STEPS) < 1e-9
    assert abs(last_point["reward"] - sortie["episode_reward"]) < 1e-9
    page.click("#btn-stop")
    expect(page.get_by_test_id("state")).to_contain_text("ENDED")
    wait_for(
        lambda: console.call("olga", "GET", f"/api/sorties/{sortie_id}").json()["state"] == "ended",
        what="the sortie to end",
    )


def test_the_override_keys_compose_and_enter_sends(pages: OpenPage, console: LiveConsole) -> None:
    sortie = create_sortie(console, "olga", river_seed=3)
    page = pages("olga")
    page.goto(f"/overseer.html?sortie={sortie['id']}")
    page.click("#btn-start")
    wait_open_step(page, 0)
    page.keyboard.press("a")  # yaw left
    page.keyboard.press("j")  # lateral left
    page.keyboard.press("j")  # again: lateral back to hold
    expect(page.locator("#composed")).to_contain_text("override: yaw left")
    page.keyboard.press("Backspace")
    expect(page.locator("#composed")).to_have_text("")
    page.keyboard.press("w")
    page.keyboard.press("Enter")
    wait_executed(page, 0)
    step = console.call("olga", "GET", f"/api/sorties/{sortie['id']}/steps/0").json()
    assert step["intervened"] is True
    assert step["human_action"] == [0, 1, 1, 1]
    # m toggles the water mask overlay and says so.
    page.keyboard.press("m")
    expect(page.locator("#fpv-note")).to_contain_text("mask off")
    # Escape is the e-stop: the vehicle holds, the sortie pauses, the bar turns amber.
    page.keyboard.press("Escape")
    expect(page.get_by_test_id("state")).to_contain_text("E-STOP")
    expect(page.locator("#topbar")).to_have_attribute("data-tone", "hold")
    expect(page.locator("#approve")).to_be_disabled()
    shoot(page, "flight-estop")
    page.click("#btn-resume")
    wait_open_step(page, 1)


def test_veto_mode_counts_down_and_any_key_stops_it(pages: OpenPage, console: LiveConsole) -> None:
    sortie = create_sortie(console, "olga", river_seed=5, mode="veto", veto_window_s=3)
    page = pages("olga")
    page.goto(f"/overseer.html?sortie={sortie['id']}")
    expect(page.get_by_test_id("link")).to_have_text("link ok")
    page.click("#btn-start")
    # t=0: nobody acts, the countdown runs out and the proposal flies.
    wait_open_step(page, 0)
    expect(page.locator("#decide-status")).to_contain_text("any key stops the countdown")
    shoot(page, "veto-countdown")
    wait_executed(page, 0, timeout_ms=20_000)
    first = console.call("olga", "GET", f"/api/sorties/{sortie['id']}/steps/0").json()
    assert first["intervened"] is False
    # t=1: a key (here the mask toggle) stops the countdown; the step then waits.
    wait_open_step(page, 1)
    page.keyboard.press("m")
    expect(page.locator("#decide-status")).to_contain_text("countdown stopped at t=1")
    # The stop reached the gate: t=1 has no countdown left, so it cannot fly by itself (a
    # stopped step waits for the overseer: tests/core/runner/test_gate.py), and nothing
    # has to sit out the veto window to see it.
    run = console.state.manager.get(sortie["id"])
    assert run is not None and run.gate is not None
    gate = run.gate
    wait_for(
        lambda: (step := gate.open_step) is not None and step.t == 1 and step.countdown_stopped,
        what="t=1's countdown stopped at the gate",
    )
    assert gate.open_step is not None and gate.open_step.countdown_ends_at is None
    assert steps_of(console, "olga", sortie["id"])["total"] == 1  # t=1 did not fly by itself
    expect(page.locator("#proposal-what")).to_have_text("space flies t=1:")
    page.keyboard.press("Space")
    wait_executed(page, 1)
    assert steps_of(console, "olga", sortie["id"])["total"] == 2


# A slow machine: every image takes 0.4 s to decode, four steps' worth at 10 Hz.
SLOW_DECODE = """
const decode = window.createImageBitmap.bind(window);
window.createImageBitmap = (...args) =>
  new Promise((done) => setTimeout(done, 400)).then(() => decode(...args));
"""


def test_the_fpv_keeps_drawing_while_frames_arrive_faster_than_they_decode(
    pages: OpenPage, console: LiveConsole
) -> None:
    page = pages("olga")
    page.add_init_script(SLOW_DECODE)
    # Auto mode: the scripted overseer keeps the novice flying at 10 Hz without a person.
    sortie = create_sortie(console, "olga", river_seed=7, mode="auto", step_hz=10)
    page.goto(f"/overseer.html?sortie={sortie['id']}")
    expect(page.get_by_test_id("link")).to_have_text("link ok")
    page.click("#btn-start")

    def drawn_t() -> int | None:
        found = re.match(r"t=(\d+)", page.locator("#fpv-note").inner_text())
        return int(found.group(1)) if found else None

    first = wait_for(
        lambda: (t := drawn_t()) is not None and t >= 10 and t,
        timeout_s=30,
        what="a frame past t=10 drawn while the sortie flies",
    )
    wait_for(
        lambda: (t := drawn_t()) is not None and t > first,
        timeout_s=30,
        what="a newer frame drawn after it",
    )
    state = console.call("olga", "GET", f"/api/sorties/{sortie['id']}").json()["state"]
    assert state == "running"  # drawn while frames kept coming, not only the last one
    console.call("olga", "POST", f"/api/sorties/{sortie['id']}/stop")
