"""Every random stream of the protocol, derived from (run seed, purpose) by a stable hash.

No stream depends on scheduling (which worker runs what, in which order), so the same
command writes the same results.json with one worker or several.
"""

from __future__ import annotations

import zlib

from core.learn.seeds import check_eval_seeds

# Evaluation river seeds (core.learn.seeds.EVAL_RIVER_SEEDS): the novice was pretrained
# on the disjoint training range, and its own manifest scores rivers 0-3, so the protocol
# starts further up to fly rivers nothing else reports on.
PROTOCOL_RIVER_BASE = 100
HELDOUT_RIVER_BASE = 400  # rivers no checkpoint saw: the generalisation evaluation
ONLINE_RIVER_BASE = 600
MAX_SEEDS = 200  # keeps the three river ranges inside the evaluation seeds, disjoint
# Protocol seeds reserved for choosing (the update-budget sweep, the product default's
# settings): a reported run refuses them, so nothing is chosen on what is reported.
RESERVED_SEEDS = range(190, 200)


def stream_seed(seed: int, *parts: object) -> int:
    """A 31-bit seed for the stream named ``parts`` of run seed ``seed``."""
    key = "/".join(str(p) for p in (seed, *parts))
    return zlib.crc32(key.encode()) & 0x7FFF_FFFF


def protocol_river_seed(seed: int) -> int:
    """The river of run seed ``seed`` for the offline protocol (HITL data + evaluations)."""
    river = PROTOCOL_RIVER_BASE + seed
    check_eval_seeds([river])
    return river


def heldout_river_seed(seed: int) -> int:
    """The river of run seed ``seed`` that no checkpoint was trained on (held-out ICs)."""
    river = HELDOUT_RIVER_BASE + seed
    check_eval_seeds([river])
    return river


def online_river_seed(seed: int) -> int:
    """The river of run seed ``seed`` for the online deployment scenario."""
    river = ONLINE_RIVER_BASE + seed
    check_eval_seeds([river])
    return river
