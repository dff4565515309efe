"""Active queries: which ordinary steps the drone asks its overseer to demonstrate.

A *query rule* scores each proposal and says whether to ask (``core.queries.rules``); a
``QueryPlanner`` (``core.queries.planner``) applies a sortie's label budget and minimum
gap around it and keeps the rule's state. The loop asks through
``core.runner.querying.QueryingDecider``. Nothing here imports torch: a rule costs well
under a millisecond per step.
"""

from core.queries.planner import QueryPlanner
from core.queries.rules import (
    EntropyProportional,
    QueryRule,
    StratifiedRandom,
    UncertainNovel,
    make_rule,
    motion_entropy,
)
from core.queries.types import (
    QUERY_RULES,
    QueryAnswer,
    QueryAsk,
    QueryContext,
    QueryResult,
    QuerySettings,
    QuerySettingsError,
)

__all__ = [
    "QUERY_RULES",
    "EntropyProportional",
    "QueryAnswer",
    "QueryAsk",
    "QueryContext",
    "QueryPlanner",
    "QueryResult",
    "QueryRule",
    "QuerySettings",
    "QuerySettingsError",
    "StratifiedRandom",
    "UncertainNovel",
    "make_rule",
    "motion_entropy",
]
