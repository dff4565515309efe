"""The padded batch: shifts, masks, Eq. pref_dataset, canonicalisation, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from core.buffer import HitlBuffer, HitlStep
from core.learn import EmptyBufferError, build_batch
from core.model import RiverNetConfig

from .buffers import make_buffer


def _step(a, h=None, excluded=False) -> HitlStep:
    return HitlStep(
        obs=np.ones(256, dtype=np.uint8),
        agent_action=a,
        human_action=h,
        executed_action=h if h is not None else a,
        intervened=h is not None,
        excluded=excluded,
    )


def test_shapes_padding_and_prev_actions() -> None:
    buf = make_buffer((4, 2))
    bt = build_batch(buf, RiverNetConfig())
    assert bt.obs.shape == (2, 4, 256) and bt.prev_actions.shape == (2, 4, 4)
    assert bt.in_episode.tolist() == [[True] * 4, [True, True, False, False]]
    assert bt.prev_actions[0, 0].tolist() == [1, 1, 1, 1]  # first previous action: no-op
    ep = buf.episodes[0]
    for t in range(1, 4):
        assert tuple(bt.prev_actions[0, t].tolist()) == ep[t - 1].executed_action
    assert bt.n_steps == 6 and bt.n_episodes == 2


def test_pref_mask_is_eq_pref_dataset_and_excluded_dropped() -> None:
    buf = HitlBuffer()
    buf.append_episode(
        [
            _step((1, 1, 1, 1)),  # approved
            _step((0, 1, 1, 1), h=(2, 1, 1, 1)),  # override, different: in D_pref
            _step((0, 1, 1, 1), h=(0, 1, 1, 1)),  # intervened but same action: not in D_pref
            _step((1, 0, 1, 1), h=(1, 2, 1, 1), excluded=True),  # excluded: out of losses
            _step((1, 1, 0, 1)),
        ]
    )
    bt = build_batch(buf, RiverNetConfig())
    assert bt.pref.tolist() == [[False, True, False, False, False]]
    assert bt.intervened.tolist() == [[False, True, True, True, False]]
    assert bt.valid.tolist() == [[True, True, True, False, True]]
    assert bt.in_episode.all()  # the excluded step still feeds the GRU
    assert tuple(bt.prev_actions[0, 4].tolist()) == (1, 2, 1, 1)
    assert bt.n_preferences == 1 and bt.n_interventions == 2 and bt.n_steps == 4


def test_blocked_human_action_canonicalised() -> None:
    buf = HitlBuffer()
    buf.append_episode([_step((1, 1, 0, 1), h=(1, 1, 2, 1)), _step((1, 1, 1, 1))])
    bt = build_batch(buf, RiverNetConfig())
    assert bt.human[0, 0].tolist() == [1, 1, 1, 1]  # 'back' -> no-op, never -inf log-prob
    assert bt.prev_actions[0, 1].tolist() == [1, 1, 2, 1]  # GRU input kept as recorded


def test_fingerprint_tracks_data() -> None:
    cfg = RiverNetConfig()
    a, b = build_batch(make_buffer(seed=0), cfg), build_batch(make_buffer(seed=0), cfg)
    c = build_batch(make_buffer(seed=1), cfg)
    assert a.fingerprint == b.fingerprint != c.fingerprint


def test_empty_buffers_refused() -> None:
    with pytest.raises(EmptyBufferError, match="no step"):
        build_batch(HitlBuffer(), RiverNetConfig())
    buf = HitlBuffer()
    buf.append_episode([_step((1, 1, 1, 1), excluded=True)])
    with pytest.raises(EmptyBufferError, match="excluded"):
        build_batch(buf, RiverNetConfig())
