"""Surviving mutants that cannot change behaviour, each with the reason (bench/mutation.py).

Keyed by mutmut's mutant name; a name that no longer survives is simply not used. Only a
mutant that no test could ever tell apart belongs here: anything else is a test gap.
"""

EQUIVALENT: dict[str, str] = {}
