"""From stored sorties to the learning core's buffer D and to D_pref.

Each sortie becomes one episode, steps in t order, with relabels applied: the latest
revision of a step sets its a^h, m, f and exclusion. a^e stays as recorded (what was
flown); a relabelled step carries ``relabelled=True`` so the buffer knows a^e may then
differ from the revised decision (e.g. a missed intervention: m=1, a^h=X, a^e=a^a).
Excluded steps stay in their episode, flagged, so the recurrent encoder still sees the
whole sequence; the learning core leaves them out of the losses. An answered query
(migration 0007) becomes a step with ``demonstrated=True`` and its ``query_probability``,
so a learner weights the label by its inverse (``HitlStep.label_weight``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from core.actions import Action
from core.buffer import HitlBuffer, HitlStep
from core.learn.validation_gate import ShadowEpisodes
from storage.codec import decode_action, unpack_obs
from storage.errors import DatasetError, UnknownSortieError
from storage.models import DecisionSource, Relabel, Scenario, Sortie, Step
from storage.relabels import Decision, latest_relabels, recorded_decision, relabel_decision


def build_buffer(session: Session, sortie_ids: Sequence[int]) -> HitlBuffer:
    """The buffer of these sorties, one episode each in the order given, relabels applied."""
    ids = [int(i) for i in sortie_ids]
    if len(set(ids)) != len(ids):
        raise DatasetError(f"sortie ids must not repeat: {ids}")
    known = set(session.scalars(select(Sortie.id).where(Sortie.id.in_(ids))))
    missing = [i for i in ids if i not in known]
    if missing:
        raise UnknownSortieError(f"sorties {missing} do not exist")
    steps_by_sortie: dict[int, list[Step]] = {i: [] for i in ids}
    for step in session.scalars(
        select(Step).where(Step.sortie_id.in_(ids)).order_by(Step.sortie_id, Step.t)
    ):
        steps_by_sortie[step.sortie_id].append(step)
    latest = latest_relabels(session, sortie_ids=ids)
    buffer = HitlBuffer()
    for sortie_id in ids:
        rows = steps_by_sortie[sortie_id]
        if not rows:
            raise DatasetError(f"sortie {sortie_id} has no recorded steps")
        for expected_t, row in enumerate(rows):
            if row.t != expected_t:
                raise DatasetError(f"sortie {sortie_id} has no step t={expected_t} (gap in record)")
        buffer.append_episode([to_hitl_step(row, latest.get(row.id)) for row in rows])
    return buffer


def is_demonstration(step: Step, decision: Decision, relabelled: bool) -> bool:
    """Whether a stored step is an answered query in the buffer: asked, and its decision
    gives a motion without calling it an override. As recorded, the answer says so; an
    annotator's revision of an asked step that sets a motion (m = 0) is a demonstration
    too (its inclusion probability is the ask's), one that makes it an override is an
    intervention, one that clears the motion is no label."""
    if step.query_rule is None or decision.intervened or decision.human_action is None:
        return False
    return relabelled or step.query_answer == "demonstrated"


def to_hitl_step(step: Step, relabel: Relabel | None) -> HitlStep:
    """One stored step (and its winning revision, if any) as a buffer step."""
    decision = relabel_decision(relabel) if relabel is not None else recorded_decision(step)
    demonstrated = is_demonstration(step, decision, relabel is not None)
    return HitlStep(
        demonstrated=demonstrated,
        query_probability=float(step.query_probability or 1.0) if demonstrated else 1.0,
        obs=unpack_obs(step.obs_bits),
        agent_action=decode_action(step.agent_action),
        human_action=decision.human_action,
        executed_action=decode_action(step.executed_action),
        intervened=decision.intervened,
        label=decision.label,
        agent_logp=step.agent_logp,
        true_reward=step.true_reward,
        done=step.done,
        end_reason=step.end_reason,
        excluded=decision.excluded,
        relabelled=relabel is not None,
    )


@dataclass(frozen=True)
class PreferencePair:
    """One member of D_pref: at step ``t`` of episode ``episode``, a^h is preferred to a^a."""

    episode: int
    t: int
    obs: np.ndarray
    preferred: Action  # a^h
    rejected: Action  # a^a


def build_preferences(buffer: HitlBuffer) -> list[PreferencePair]:
    """D_pref (Eq. pref_dataset): intervened steps with a^h != a^a, exclusions left out."""
    pairs = []
    for e, episode in enumerate(buffer.episodes):
        for t, step in enumerate(episode):
            if step.is_preference and not step.excluded:
                assert step.human_action is not None  # implied by is_preference
                pairs.append(PreferencePair(e, t, step.obs, step.human_action, step.agent_action))
    return pairs


# Steps nobody looked at: their a^a was executed without a decision, so it says nothing
# about what the overseer approves.
UNREVIEWED_SOURCES = (DecisionSource.AUTO, DecisionSource.TIMEOUT)


def sortie_river_seeds(session: Session, sortie_ids: Sequence[int]) -> set[int]:
    """The simulated river seeds these sorties flew (site sorties have none)."""
    ids = [int(i) for i in sortie_ids]
    stmt = (
        select(Scenario.river_seed)
        .join(Sortie, Sortie.scenario_id == Scenario.id)
        .where(Sortie.id.in_(ids), Scenario.river_seed.is_not(None))
    )
    return {int(seed) for seed in session.scalars(stmt) if seed is not None}


def recent_sorties(session: Session, *, exclude: Sequence[int] = (), limit: int = 5) -> list[int]:
    """The ``limit`` most recent ended sorties with recorded steps, leaving out ``exclude``.

    Ended only: an open sortie is still being recorded (here or on another server), so two
    reads of it (its buffer, then who decided each step) would not agree on its length.
    """
    if limit <= 0:
        return []
    has_steps = select(Step.id).where(Step.sortie_id == Sortie.id).exists()
    stmt = (
        select(Sortie.id)
        .where(has_steps, Sortie.ended_at.is_not(None))
        .order_by(Sortie.id.desc())
        .limit(limit)
    )
    if exclude:
        stmt = stmt.where(Sortie.id.not_in([int(i) for i in exclude]))
    return [int(i) for i in session.scalars(stmt)]


def build_shadow_episodes(session: Session, sortie_ids: Sequence[int]) -> ShadowEpisodes:
    """These sorties' buffer (relabels applied) and, per step, whether someone decided it
    (a person or the scripted overseer, or a later relabel)."""
    buffer = build_buffer(session, sortie_ids)
    relabelled = set(latest_relabels(session, sortie_ids=sortie_ids))
    reviewed: dict[int, list[bool]] = {int(i): [] for i in sortie_ids}
    rows = session.execute(
        select(Step.id, Step.sortie_id, Step.decision_source)
        .where(Step.sortie_id.in_(list(reviewed)))
        .order_by(Step.sortie_id, Step.t)
    )
    for step_id, sortie_id, source in rows:
        reviewed[sortie_id].append(step_id in relabelled or source not in UNREVIEWED_SOURCES)
    return ShadowEpisodes(
        sortie_ids=tuple(int(i) for i in sortie_ids),
        buffer=buffer,
        reviewed=tuple(tuple(reviewed[int(i)]) for i in sortie_ids),
    )
