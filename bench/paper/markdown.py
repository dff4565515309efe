"""The reports' Markdown pieces: numbers, intervals, tables, verdicts and figure links."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

VERDICTS = ("holds", "does not hold", "inconclusive")


def num(x: float, digits: int = 2) -> str:
    """A figure as the reports print it."""
    return f"{x:.{digits}f}"


def pct(x: float) -> str:
    """A share (0-1) as a percentage."""
    return f"{100 * x:.2f} %"


def ci(interval: Sequence[float]) -> str:
    """An interval's two ends."""
    return f"[{num(interval[0])}, {num(interval[1])}]"


def table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """A Markdown table's lines."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return lines + ["| " + " | ".join(r) + " |" for r in rows]


def bold(text: str) -> str:
    """A verdict as the reports show it."""
    return f"**{text}**"


def figure(figures: Mapping[str, str], key: str, alt: str) -> list[str]:
    """A figure's line (after a blank one), or nothing when the run drew no such figure."""
    return ["", f"![{alt}]({figures[key]})"] if key in figures else []


def count_verdicts(claims: Sequence[Mapping[str, Any]], noun: str = "") -> str:
    """ "of n tested [noun], h hold, d do not hold, i are inconclusive"."""
    tested = [c for c in claims if c["verdict"] != "not tested"]
    n = {v: sum(c["verdict"] == v for c in tested) for v in VERDICTS}
    what = f"tested {noun}" if noun else "tested"
    return (
        f"of {len(tested)} {what}, {n['holds']} hold, {n['does not hold']} do not hold, "
        f"{n['inconclusive']} are inconclusive"
    )
