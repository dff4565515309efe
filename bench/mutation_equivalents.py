"""Surviving mutants that cannot change behaviour, each with the reason (bench/mutation.py).

Keyed by mutmut's mutant name; a name that no longer survives is simply not used. Only a
mutant that no test could ever tell apart belongs here: anything else is a test gap.
"""

_CAST = "typing.cast does nothing at run time: cast(None, x) is x"
_ZIP_STRICT = "the shape check just above guarantees 4 values for 4 branches"

_SET_TO_NONE = (
    "each head's loss is built from the whole head, so every backward writes every one of"
    " its gradients: zeroing the old gradient instead of freeing it gives Adam the same one"
)
_BOOL_MASK = "a bool mask in arithmetic is promoted to the other operand's dtype: the same values"

EQUIVALENT: dict[str, str] = {
    # core/actions.py
    "core.actions.x_validate_action__mutmut_17": (
        "issubdtype(None, integer) is False, so integer arrays also take the mod-1 test,"
        " which they always pass"
    ),
    "core.actions.x_validate_action__mutmut_39": _ZIP_STRICT,
    "core.actions.x_validate_action__mutmut_42": _ZIP_STRICT,
    "core.actions.x_validate_action__mutmut_43": _ZIP_STRICT,
    # core/learn/losses.py
    "core.learn.losses.x_masked_mean__mutmut_2": (
        "mask.to(None) keeps the bool mask: x * m promotes it to x's dtype and m.sum() is"
        " the exact integer count, so the same mean (and 0 for an empty mask)"
    ),
    "core.learn.losses.x_reward_to_go__mutmut_3": _BOOL_MASK,
    "core.learn.losses.x_reward_to_go__mutmut_12": (
        "the windows [j, j + T) for j < K never reach past T + K - 1: extra zero padding is"
        " never read"
    ),
    "core.learn.losses.x_standardise_per_episode__mutmut_3": _BOOL_MASK,
    # core/learn/retrain.py
    "core.learn.retrain.x__inner_loop__mutmut_140": _SET_TO_NONE,
    "core.learn.retrain.x__inner_loop__mutmut_141": _SET_TO_NONE,
    "core.learn.retrain.x__inner_loop__mutmut_321": _SET_TO_NONE,
    "core.learn.retrain.x__inner_loop__mutmut_322": _SET_TO_NONE,
    "core.learn.retrain.x_retrain__mutmut_30": (
        "z is computed under no_grad and only the heads have optimisers, so the encoder gets"
        " neither a gradient nor a step either way; retrain sets requires_grad back at the end"
    ),
    # storage/recorder.py
    "storage.recorder.x__integrity_reason__mutmut_8": (
        "both backends' unique-violation messages also say 'unique' (SQLite 'UNIQUE"
        " constraint failed', PostgreSQL 'duplicate key value violates unique constraint')"
    ),
    "storage.recorder.x__integrity_reason__mutmut_9": (
        "both backends' unique-violation messages also say 'unique': the 'duplicate' test"
        " never decides"
    ),
    "storage.recorder.x__insert_if_sortie_open__mutmut_2": _CAST,
    "storage.recorder.x__require_open_sortie__mutmut_2": _CAST,
    "storage.recorder.xǁSortieRecorderǁ__init____mutmut_4": _CAST,
    "storage.recorder.x__first_line__mutmut_5": (
        "an IntegrityError raised by the driver always carries .orig: the else branch is"
        " not reachable"
    ),
    # storage/checkpoints.py
    "storage.checkpoints.x_lineage__mutmut_15": (
        "session.get(Checkpoint, None) returns None, which is what the else branch gives"
    ),
    # storage/dataset.py
    "storage.dataset.x_build_buffer__mutmut_18": (
        "steps are grouped per sortie in a dict, so only the order by t within a sortie matters"
    ),
    # storage/users.py
    "storage.users.x_issue_token__mutmut_23": (
        "secrets.token_urlsafe(None) draws the default 32 bytes: the same token length"
    ),
}
