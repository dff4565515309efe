"""Method names and parsing."""

from __future__ import annotations

import pytest

from core.learn import Method, UnknownMethodError


def test_names_and_parse() -> None:
    assert [m.value for m in Method] == [
        "SPAR-H",
        "SPAR-P",
        "SPAR-R",
        "SPAR-D",
        "IWR",
        "HG-DAgger",
        "COACH",
        "SPAR-HA",
        "SPAR-Q",
    ]
    assert [m.value for m in Method.paper_methods()] == [m.value for m in Method][:7]
    assert Method.parse("spar_ha") is Method.SPAR_HA
    assert Method.parse("spar-q") is Method.SPAR_Q
    assert Method.parse("SPAR-H") is Method.SPAR_H
    assert Method.parse("spar_h") is Method.SPAR_H
    assert Method.parse("hg-dagger") is Method.HG_DAGGER
    assert Method.parse("HG_DAGGER") is Method.HG_DAGGER
    assert Method.parse(Method.COACH) is Method.COACH


def test_unknown_method_lists_valid_names() -> None:
    with pytest.raises(UnknownMethodError, match=r"'PPO'.*SPAR-H, SPAR-P.*COACH"):
        Method.parse("PPO")
