"""Veto mode at the smallest window (0.2 s) with the page's main thread under load: the page
shows each step a step or two after the server opened it, so a key press often names a
step that already flew. Every press must still stop the drone: the step open when the stop
arrives waits for the overseer, and the page shows which step that is and its proposal. An
override sent for a step that flew is never applied to another one: that step waits and
the page offers it again."""

from __future__ import annotations

import pytest
from playwright.sync_api import Page, expect

from server.sorties.run import SortieRun
from tests.web.conftest import OpenPage, create_sortie, steps_of, wait_for
from tests.web.console_pages import shoot
from tests.web.live_console import LiveConsole

pytestmark = pytest.mark.slow  # a real browser against a real server: seconds per test

ROUNDS = 20
WINDOW_S = 0.2  # the smallest window the API allows
CPU_SLOWDOWN = 4  # CDP CPU throttling: every script runs this many times slower
# A busy main thread on top: 40 ms of every 50 ms, so keys and messages queue behind it.
BUSY_LOOP = """() => {
    window.__busy = setInterval(() => {
        const end = performance.now() + 40;
        while (performance.now() < end) {}
    }, 50);
}"""
# A key that reaches the server after the episode's last step stops nothing: at the 0.2 s
# window the page lags the server by a step or two (the docstring), so the episode may fly
# that many steps after the key; more would mean the key was lost.
LAST_STEPS_AFTER_A_KEY = 3
SHOWS_A_COUNTDOWN = (
    "() => window.sparFlight.countdown !== null || window.sparFlight.state === 'ended'"
)


def stopped_step(run: SortieRun) -> int | None:
    """The step the server holds open with its countdown stopped, if any."""
    assert run.gate is not None
    open_step = run.gate.open_step
    return open_step.t if open_step is not None and open_step.countdown_stopped else None


def fly_until_stopped(page: Page, run: SortieRun) -> tuple[int, int] | str:
    """Wait for the page to show a running countdown and press a key: (the step the page
    showed, the step that stopped); "ended" when the episode ended first, "too late" when
    the stop reached the server after the episode's last step had flown."""
    page.wait_for_function(SHOWS_A_COUNTDOWN, timeout=30_000)
    shown = page.evaluate("window.sparFlight.proposal?.t ?? -1")
    if page.evaluate("window.sparFlight.state") == "ended":
        return "ended"
    flown_at_press = run.stats.steps
    page.keyboard.press("q")  # no command of its own: only "any key stops the countdown"
    gate = run.gate
    assert gate is not None
    wait_for(
        lambda: stopped_step(run) is not None or not run.live,
        what=f"the server to stop a countdown after the key (the page showed t={shown})",
    )
    stopped = stopped_step(run)
    if stopped is None:
        # The episode ended before the stop could hold a step: the stop came after the last
        # step was decided (it would have made the next step wait, ``stop_pending``) or
        # after the sortie had ended (the page was behind by that much). Either way within
        # a step or two of the key; a key that was lost would have let it fly on.
        flown_after = run.stats.steps - flown_at_press
        assert flown_after <= LAST_STEPS_AFTER_A_KEY, (
            f"the key at t={shown} stopped nothing: {flown_after} more steps flew before the "
            f"episode ended (stop pending: {gate.stop_pending})"
        )
        return "too late"
    return int(shown), stopped


def start_loaded_veto_sortie(page: Page, console: LiveConsole, river_seed: int) -> SortieRun:
    """A veto sortie at the smallest window, flying, on a page under load."""
    sortie = create_sortie(
        console, "olga", preset="easy", river_seed=river_seed, mode="veto", veto_window_s=WINDOW_S
    )
    page.goto(f"/overseer.html?sortie={sortie['id']}")
    expect(page.get_by_test_id("link")).to_have_text("link ok")
    page.context.new_cdp_session(page).send(
        "Emulation.setCPUThrottlingRate", {"rate": CPU_SLOWDOWN}
    )
    page.evaluate(BUSY_LOOP)
    run = console.state.manager.get(sortie["id"])
    assert run is not None
    page.click("#btn-start")
    return run


def approve_and_wait(page: Page, run: SortieRun, t: int) -> None:
    """Approve step ``t`` (stopped) once the page shows it, and wait until it flew."""
    expect(page.locator("#proposal-what")).to_have_text(f"space flies t={t}:")
    page.keyboard.press("Space")
    wait_for(lambda: run.loop.t > t or not run.live, what=f"t={t} to fly")


def end_sortie(console: LiveConsole, run: SortieRun) -> None:
    console.call("olga", "POST", f"/api/sorties/{run.sortie_id}/stop")
    wait_for(lambda: not run.live, what="the sortie to end")


def fly_one_sortie(
    page: Page, console: LiveConsole, river_seed: int, rounds: int
) -> tuple[list[bool], int]:
    """Up to ``rounds`` key presses in one veto sortie, each checked to have stopped the
    drone: per press whether it named a step that had already flown, and the number of
    presses that came after the episode's last step."""
    run = start_loaded_veto_sortie(page, console, river_seed)
    late: list[bool] = []
    too_late = 0
    stopped_ts: list[int] = []
    while len(late) < rounds and run.live:
        outcome = fly_until_stopped(page, run)
        if isinstance(outcome, str):
            too_late += outcome == "too late"
            break
        _, stopped = outcome
        # It waits for the overseer: nothing after it flew, the page shows it and what it
        # proposes, and no countdown runs on the page.
        assert run.loop.t == stopped and run.stats.steps == stopped
        expect(page.locator("#proposal-what")).to_have_text(f"space flies t={stopped}:")
        expect(page.locator("#decide-status")).to_contain_text(f"countdown stopped at t={stopped}")
        proposal = run.loop.pending_proposal
        assert proposal is not None
        assert page.evaluate("window.sparFlight.proposal.action") == list(proposal.action)
        assert page.evaluate("window.sparFlight.countdown") is None
        assert stopped_step(run) == stopped  # still waiting once the page caught up
        # Late: the key named a step that had flown; the page says so beside the stop.
        was_late = "flew before your key arrived" in page.locator("#decide-status").inner_text()
        if was_late and not any(late):
            shoot(page, "veto-late-stop")  # what the overseer sees after a late key
        late.append(was_late)
        stopped_ts.append(stopped)
        approve_and_wait(page, run, stopped)
    end_sortie(console, run)
    steps = steps_of(console, "olga", run.sortie_id)["items"]
    humans = [s["t"] for s in steps if s["decision_source"] == "human"]
    assert humans == stopped_ts  # the overseer decided exactly the steps that stopped
    assert all(s["decision_source"] == "timeout" for s in steps if s["t"] not in humans)
    return late, too_late


def test_a_key_stops_the_countdown_every_time_at_the_smallest_window_under_load(
    pages: OpenPage, console: LiveConsole
) -> None:
    page = pages("olga")
    late: list[bool] = []
    too_late = sorties = 0
    while len(late) < ROUNDS:
        assert sorties < 10, f"{len(late)} stops in {sorties} sorties: the episodes keep ending"
        held, after_the_end = fly_one_sortie(page, console, 31 + sorties, ROUNDS - len(late))
        late += held
        too_late += after_the_end
        sorties += 1
    # For the record (pytest -s): how often the page lagged the server.
    print(
        f"{len(late)} of {ROUNDS} key presses stopped the countdown; {sum(late)} named a step "
        f"that had already flown; {too_late} more came after an episode's last step; "
        f"{sorties} sorties"
    )


OVERRIDE_ROUNDS = 10
YAW_LEFT = [1, 0, 1, 1]
# Compose yaw left and send it at once, as quick hands do: both keys in one task, so the
# page cannot catch up in between. Returns the step shown and the one the override named.
QUICK_OVERRIDE = """() => {
    const shown = window.sparFlight.proposal?.t ?? null;
    for (const key of ["a", "Enter"]) {
        document.dispatchEvent(new KeyboardEvent("keydown", { key, bubbles: true }));
    }
    return [shown, window.sparFlight.sentFor];
}"""


def stored_step(console: LiveConsole, run: SortieRun, t: int) -> dict | None:
    res = console.call("olga", "GET", f"/api/sorties/{run.sortie_id}/steps/{t}")
    return dict(res.json()) if res.status_code == 200 else None


def override_round(page: Page, console: LiveConsole, run: SortieRun) -> tuple[str, int | None]:
    """One quick override while a countdown shows: ("applied", t) when it reached the step
    the page showed, ("late", t) when that step had flown (the override was refused and
    the step open now waits, offered again), ("stopped", None) when the page showed no
    step to override (only the stop went); ("ended", None) if the episode ended first."""
    page.wait_for_function(SHOWS_A_COUNTDOWN, timeout=30_000)
    if page.evaluate("window.sparFlight.state") == "ended":
        return "ended", None
    shown, sent = page.evaluate(QUICK_OVERRIDE)

    def settled() -> str | None:
        if sent is not None and sent == shown:
            step = stored_step(console, run, sent)
            if step is not None and step["decision_source"] == "human":
                return "applied"
            if step is not None and stopped_step(run) is not None:
                return "late"
        elif stopped_step(run) is not None:
            return "stopped"
        return None if run.live else "ended"

    outcome = wait_for(settled, what=f"the override for t={sent} to settle")
    if outcome != "late":
        return outcome, sent if outcome == "applied" else None
    waiting = stopped_step(run)
    assert waiting is not None and waiting > sent
    # Offered again: the page shows the step that waits and says the override did not apply.
    expect(page.locator("#proposal-what")).to_have_text(f"space flies t={waiting}:")
    expect(page.locator("#decide-status")).to_contain_text("not applied")
    return "late", sent


def test_a_late_override_is_never_applied_to_a_step_the_overseer_has_not_seen(
    pages: OpenPage, console: LiveConsole
) -> None:
    page = pages("olga")
    outcomes: list[str] = []
    sorties = 0
    while outcomes.count("applied") + outcomes.count("late") < OVERRIDE_ROUNDS:
        assert sorties < 10, f"{outcomes} in {sorties} sorties: the episodes keep ending"
        run = start_loaded_veto_sortie(page, console, 51 + sorties)
        sorties += 1
        applied: list[int] = []
        while run.live and outcomes.count("applied") + outcomes.count("late") < OVERRIDE_ROUNDS:
            outcome, t = override_round(page, console, run)
            outcomes.append(outcome)
            if outcome == "ended":
                break
            if outcome == "applied":
                assert t is not None
                applied.append(t)
                continue
            waiting = stopped_step(run)
            if waiting is not None:
                approve_and_wait(page, run, waiting)  # decide what the page now shows
        end_sortie(console, run)
        steps = steps_of(console, "olga", run.sortie_id)["items"]
        # The override reached exactly the steps the page showed when it was sent.
        assert [s["t"] for s in steps if s["intervened"]] == applied
        assert all(s["human_action"] == YAW_LEFT for s in steps if s["intervened"])
    print(
        f"{outcomes.count('applied')} overrides reached the step shown, "
        f"{outcomes.count('late')} came late and were not applied (the open step waited), "
        f"{outcomes.count('stopped')} only stopped; {sorties} sorties"
    )
