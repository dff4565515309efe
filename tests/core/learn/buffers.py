"""Small seeded HITL buffers for the learning tests."""

from __future__ import annotations

import numpy as np

from core.actions import Action
from core.buffer import HitlBuffer, HitlStep


def _action(rng: np.random.Generator) -> Action:
    a = [int(x) for x in rng.integers(0, 3, 4)]
    if a[2] == 2:  # the default switches block 'back'; the policy never proposes it
        a[2] = 1
    return (a[0], a[1], a[2], a[3])


def make_buffer(
    lengths: tuple[int, ...] = (6, 5, 7),
    intervene_every: int | None = 3,
    seed: int = 0,
) -> HitlBuffer:
    """Random 0/1 obs; every ``intervene_every``-th step an override with a different action."""
    rng = np.random.default_rng(seed)
    buf = HitlBuffer()
    k = 0
    for n in lengths:
        steps = []
        for t in range(n):
            a = _action(rng)
            m = intervene_every is not None and k % intervene_every == intervene_every - 1
            h = None
            if m:
                h = _action(rng)
                while h == a:
                    h = _action(rng)
            steps.append(
                HitlStep(
                    obs=rng.integers(0, 2, 256).astype(np.uint8),
                    agent_action=a,
                    human_action=h,
                    executed_action=h if h is not None else a,
                    intervened=m,
                    done=t == n - 1,
                )
            )
            k += 1
        buf.append_episode(steps)
    return buf
