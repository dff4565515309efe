"""Surviving mutants that cannot change behaviour, each with the reason (bench/mutation.py).

Keyed by mutmut's mutant name; a name that no longer survives is simply not used. Only a
mutant that no test could ever tell apart belongs here: anything else is a test gap.
"""

_ZIP_STRICT = "the shape check just above guarantees 4 values for 4 branches"

EQUIVALENT: dict[str, str] = {
    # core/actions.py
    "core.actions.x_validate_action__mutmut_17": (
        "issubdtype(None, integer) is False, so integer arrays also take the mod-1 test,"
        " which they always pass"
    ),
    "core.actions.x_validate_action__mutmut_39": _ZIP_STRICT,
    "core.actions.x_validate_action__mutmut_42": _ZIP_STRICT,
    "core.actions.x_validate_action__mutmut_43": _ZIP_STRICT,
}
