"""Sorties: create and fly (overseer, admin), list and read with their steps (every role)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from fastapi import APIRouter, HTTPException, Query, status
from sqlalchemy.orm import Session

from core.queries import QuerySettings, QuerySettingsError
from core.runner import DecisionConflictError
from core.vehicle import CommandFailedError, PreflightError
from server.api.params import IdPath, OffsetQuery, OptionalIdQuery, StepPath
from server.api.presenters import revisions_public, sortie_public, step_public
from server.api.schemas import (
    DecisionIn,
    DecisionOut,
    HandoverIn,
    SortieCreate,
    SortieList,
    SortiePublic,
    StepList,
    StepPublic,
    VehicleStatus,
)
from server.api.strict_json import StrictJSONRoute
from server.deps import AnyRole, Flier, SessionDep, StateDep
from server.sorties.manager import NoCheckpointError, TooManySortiesError
from server.sorties.run import (
    NotInControlError,
    SortieRun,
    SortieSpec,
    SortieStateError,
)
from server.sorties.vehicles import FlightCommandError
from storage.accounts import user_by_name, usernames
from storage.audit import record_audit
from storage.errors import NotFoundError
from storage.models import Role
from storage.relabels import decision_history, latest_relabel, latest_relabels
from storage.server_leases import live_servers
from storage.sortie_queries import SortieFilter, search_sorties, summaries
from storage.sorties import sortie_exists, step_at, step_page

router = APIRouter(prefix="/sorties", tags=["sorties"], route_class=StrictJSONRoute)
# The routes that act on a sortie answer 409 when it is not flying here or cannot do it.
CONFLICT: dict[int | str, dict[str, Any]] = {
    409: {"description": "Not flying on this server, or not possible now"}
}


def _public(session: Session, state: StateDep, sortie_id: int) -> SortiePublic:
    found = summaries(session, [sortie_id])
    if not found:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"sortie {sortie_id} does not exist")
    return sortie_public(found[0], state.manager.get(sortie_id), live_servers=_alive(session))


def _alive(session: Session) -> frozenset[str]:
    """The servers whose lease holds: their open sorties are live, here or elsewhere."""
    return frozenset(server.id for server in live_servers(session))


def _live(state: StateDep, session: Session, sortie_id: int) -> SortieRun:
    run = state.manager.get(sortie_id)
    if run is None:
        if not sortie_exists(session, sortie_id):
            raise HTTPException(status.HTTP_404_NOT_FOUND, f"sortie {sortie_id} does not exist")
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"sortie {sortie_id} is not flying on this server"
        )
    return run


@router.post(
    "", response_model=SortiePublic, status_code=status.HTTP_201_CREATED, responses=CONFLICT
)
def create_sortie(
    body: SortieCreate, principal: Flier, session: SessionDep, state: StateDep
) -> SortiePublic:
    """Open a simulated sortie (state ``ready``); its creator controls it. ``queries``
    (rule, label_budget, min_gap; fields not given take the admin's defaults) says which
    steps the overseer is asked to demonstrate; 422 with the reason for values it refuses."""
    given = body.queries.model_dump(exclude_none=True) if body.queries is not None else {}
    try:
        queries = QuerySettings.from_dict({**state.query_defaults.get().to_dict(), **given})
    except QuerySettingsError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, f"queries: {exc}") from exc
    spec = SortieSpec(
        preset=body.preset,
        river_seed=body.river_seed,
        ic_seed=body.ic_seed,
        mode=body.mode,
        veto_window_s=body.veto_window_s,
        decision_timeout_s=body.decision_timeout_s or state.settings.decision_timeout_s,
        step_hz=body.step_hz,
        queries=queries,
    )
    try:
        run = state.manager.create(
            spec, checkpoint_id=body.checkpoint_id, creator=(principal.user_id, principal.username)
        )
    except NotFoundError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(exc)) from exc
    except (NoCheckpointError, TooManySortiesError) as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from exc
    except ValueError as exc:  # an IC seed that gives no valid start on this river, ...
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(exc)) from exc
    record_audit(
        session,
        action="sortie.create",
        actor_id=principal.user_id,
        target=f"sortie:{run.sortie_id}",
        detail=spec.to_config(),
    )
    return _public(session, state, run.sortie_id)


@router.get("", response_model=SortieList)
def list_sorties(
    principal: AnyRole,
    session: SessionDep,
    state: StateDep,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: OffsetQuery = 0,
    since: datetime | None = None,
    until: datetime | None = None,
    vehicle: Annotated[str | None, Query(max_length=64)] = None,
    checkpoint_id: OptionalIdQuery = None,
    has_interventions: bool | None = None,
    live: bool | None = None,
) -> SortieList:
    """Sorties, newest first, filtered."""
    f = SortieFilter(
        since=since,
        until=until,
        vehicle=vehicle,
        checkpoint_id=checkpoint_id,
        has_interventions=has_interventions,
        open_only=live,
    )
    rows, total = search_sorties(session, f, limit=limit, offset=offset)
    alive = _alive(session)
    items = [sortie_public(r, state.manager.get(r.sortie.id), live_servers=alive) for r in rows]
    return SortieList(items=items, total=total, limit=limit, offset=offset)


@router.get("/{sortie_id}", response_model=SortiePublic)
def get_sortie(
    sortie_id: IdPath, principal: AnyRole, session: SessionDep, state: StateDep
) -> SortiePublic:
    """One sortie."""
    return _public(session, state, sortie_id)


def _transition(
    sortie_id: int, action: str, principal: Flier, session: Session, state: StateDep
) -> SortiePublic:
    run = _live(state, session, sortie_id)
    flight = state.manager.flight(sortie_id)
    grounded = flight.grounded_reason() if flight is not None else None
    if action in ("start", "resume") and grounded is not None:
        raise HTTPException(status.HTTP_409_CONFLICT, f"sortie {sortie_id}: {grounded}")
    try:
        if action == "start":
            run.start()
        elif action == "pause":
            run.pause(principal.username)
        elif action == "resume":
            run.resume(principal.username)
        elif action == "estop":
            run.estop(principal.username, principal.user_id)
        elif action == "stop":
            run.stop(f"stopped by {principal.username}")
    except SortieStateError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from exc
    if action in ("stop", "resume"):  # e-stops are audited by the run itself
        record_audit(
            session,
            action=f"sortie.{action}",
            actor_id=principal.user_id,
            target=f"sortie:{sortie_id}",
        )
    return _public(session, state, sortie_id)


@router.post("/{sortie_id}/start", response_model=SortiePublic, responses=CONFLICT)
def start(
    sortie_id: IdPath, principal: Flier, session: SessionDep, state: StateDep
) -> SortiePublic:
    """Start flying a ready sortie."""
    return _transition(sortie_id, "start", principal, session, state)


@router.post("/{sortie_id}/pause", response_model=SortiePublic, responses=CONFLICT)
def pause(
    sortie_id: IdPath, principal: Flier, session: SessionDep, state: StateDep
) -> SortiePublic:
    """Hold the vehicle and wait; ``resume`` continues."""
    return _transition(sortie_id, "pause", principal, session, state)


@router.post("/{sortie_id}/resume", response_model=SortiePublic, responses=CONFLICT)
def resume(
    sortie_id: IdPath, principal: Flier, session: SessionDep, state: StateDep
) -> SortiePublic:
    """Continue after a pause or an e-stop."""
    return _transition(sortie_id, "resume", principal, session, state)


@router.post("/{sortie_id}/estop", response_model=SortiePublic, responses=CONFLICT)
def estop(
    sortie_id: IdPath, principal: Flier, session: SessionDep, state: StateDep
) -> SortiePublic:
    """Hold the vehicle at once and pause the sortie (audited)."""
    return _transition(sortie_id, "estop", principal, session, state)


@router.post("/{sortie_id}/stop", response_model=SortiePublic, responses=CONFLICT)
def stop(sortie_id: IdPath, principal: Flier, session: SessionDep, state: StateDep) -> SortiePublic:
    """End the sortie (the step in progress finishes first)."""
    return _transition(sortie_id, "stop", principal, session, state)


# ----------------------------------------------------------- MAVLink vehicle
def _flight_commander(run: SortieRun, principal: Flier) -> None:
    """Take-off and landing: an admin, or the overseer in control."""
    if principal.role != Role.ADMIN and not run.is_controller(principal.user_id):
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            "only an admin or the overseer in control may take off or land (take control first)",
        )


@router.get("/{sortie_id}/vehicle", response_model=VehicleStatus, responses=CONFLICT)
def vehicle_status(
    sortie_id: IdPath, principal: AnyRole, session: SessionDep, state: StateDep
) -> VehicleStatus:
    """The MAVLink vehicle's telemetry, whether it is airborne, what forbids a take-off."""
    _live(state, session, sortie_id)
    flight = state.manager.flight(sortie_id)
    if flight is None:
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"sortie {sortie_id} flies the built-in simulator"
        )
    return VehicleStatus.model_validate(flight.status())


@router.post("/{sortie_id}/takeoff", response_model=VehicleStatus, responses=CONFLICT)
def take_off(
    sortie_id: IdPath, principal: Flier, session: SessionDep, state: StateDep
) -> VehicleStatus:
    """Pre-flight checks, arm, climb to the take-off altitude and hover (409 with the
    reason when a check fails or the autopilot refuses)."""
    run = _live(state, session, sortie_id)
    _flight_commander(run, principal)
    try:
        status_now = state.manager.take_off(sortie_id, (principal.user_id, principal.username))
    except (PreflightError, CommandFailedError, FlightCommandError) as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from exc
    record_audit(
        session, action="sortie.takeoff", actor_id=principal.user_id, target=f"sortie:{sortie_id}"
    )
    return VehicleStatus.model_validate(status_now)


@router.post("/{sortie_id}/land", response_model=VehicleStatus, responses=CONFLICT)
def land(
    sortie_id: IdPath, principal: Flier, session: SessionDep, state: StateDep
) -> VehicleStatus:
    """Pause the sortie and land where the vehicle is; a new take-off may follow."""
    run = _live(state, session, sortie_id)
    _flight_commander(run, principal)
    try:
        status_now = state.manager.land(sortie_id, (principal.user_id, principal.username))
    except (CommandFailedError, FlightCommandError) as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from exc
    record_audit(
        session, action="sortie.land", actor_id=principal.user_id, target=f"sortie:{sortie_id}"
    )
    return VehicleStatus.model_validate(status_now)


@router.post("/{sortie_id}/control/take", response_model=SortiePublic, responses=CONFLICT)
def take_control(
    sortie_id: IdPath, principal: Flier, session: SessionDep, state: StateDep
) -> SortiePublic:
    """Control a sortie nobody controls (409 while somebody else does)."""
    run = _live(state, session, sortie_id)
    try:
        run.take_control(principal.user_id, principal.username)
    except NotInControlError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from exc
    record_audit(
        session, action="sortie.control", actor_id=principal.user_id, target=f"sortie:{sortie_id}"
    )
    return _public(session, state, sortie_id)


@router.post("/{sortie_id}/control/release", response_model=SortiePublic, responses=CONFLICT)
def release_control(
    sortie_id: IdPath, principal: Flier, session: SessionDep, state: StateDep
) -> SortiePublic:
    """Give up control (the sortie then holds at its next step until someone takes it)."""
    run = _live(state, session, sortie_id)
    try:
        run.release_control(principal.user_id)
    except NotInControlError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from exc
    return _public(session, state, sortie_id)


@router.post("/{sortie_id}/control/handover", response_model=SortiePublic, responses=CONFLICT)
def hand_over(
    sortie_id: IdPath, body: HandoverIn, principal: Flier, session: SessionDep, state: StateDep
) -> SortiePublic:
    """Hand control to another overseer (or admin)."""
    run = _live(state, session, sortie_id)
    try:
        to = user_by_name(session, body.username)
    except NotFoundError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(exc)) from exc
    if to.disabled or to.role not in (Role.OVERSEER, Role.ADMIN):
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT, f"{to.username} cannot fly (role {to.role})"
        )
    try:
        run.hand_over(principal.user_id, (to.id, to.username))
    except NotInControlError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from exc
    record_audit(
        session,
        action="sortie.handover",
        actor_id=principal.user_id,
        target=f"sortie:{sortie_id}",
        detail={"to": to.username},
    )
    return _public(session, state, sortie_id)


@router.post("/{sortie_id}/decisions", response_model=DecisionOut, responses=CONFLICT)
def decide(
    sortie_id: IdPath, body: DecisionIn, principal: Flier, session: SessionDep, state: StateDep
) -> DecisionOut:
    """Approve (``action`` null) or override the open step ``t``; 409 when late or not yours."""
    run = _live(state, session, sortie_id)
    try:
        decision, executed = run.decide(principal.user_id, body.t, body.action, body.label)
    except (DecisionConflictError, NotInControlError, SortieStateError) as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from exc
    return DecisionOut(t=body.t, executed=list(executed), intervened=decision.intervened)


# ------------------------------------------------------------------------ steps
@router.get("/{sortie_id}/steps", response_model=StepList)
def list_steps(
    sortie_id: IdPath,
    principal: AnyRole,
    session: SessionDep,
    offset: OffsetQuery = 0,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    intervened: bool | None = None,
    query: Literal["asked", "demonstrated", "skipped", "not_asked"] | None = None,
) -> StepList:
    """A page of a sortie's steps in time order (with their effective decisions);
    ``intervened`` and ``query`` (asked, demonstrated, skipped, not_asked) filter them."""
    if not sortie_exists(session, sortie_id):
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"sortie {sortie_id} does not exist")
    steps, total = step_page(
        session, sortie_id, offset=offset, limit=limit, intervened=intervened, query=query
    )
    latest = latest_relabels(session, step_ids=[s.id for s in steps])
    names = usernames(session)
    return StepList(
        items=[step_public(s, latest.get(s.id), names, None) for s in steps],
        total=total,
        offset=offset,
        limit=limit,
    )


@router.get("/{sortie_id}/steps/{t}", response_model=StepPublic)
def get_step(sortie_id: IdPath, t: StepPath, principal: AnyRole, session: SessionDep) -> StepPublic:
    """One step with its relabel history (revision 0 is as recorded)."""
    step = step_at(session, sortie_id, t)
    if step is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"sortie {sortie_id} has no step {t}")
    names = usernames(session)
    history = revisions_public(decision_history(session, step.id), names)
    return step_public(step, latest_relabel(session, step.id), names, history)
