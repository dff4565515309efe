"""Queries on steps: the rule that asked, its score and inclusion probability, the answer.

A step the policy's query rule picked (``core.queries``) was asked to the overseer, who
demonstrated a motion (it flew) or said "can't tell" (a skip; the step was then decided
as usual). Five nullable columns on ``steps`` record it, in the step's own row, so that
the query is durable in the same commit as the decision, before the vehicle acts:
``query_rule``, ``query_score``, ``query_probability`` (in (0, 1]; the label's weight is
its inverse), ``query_answer`` ('demonstrated' or 'skipped') and ``query_latency_ms``. Who
answered is the step's ``decided_by_id`` (the same overseer settles the asked step).

An answered query flies the demonstrated motion without being an intervention (its
proposal was hidden), which ``ck_steps_executed_matches_decision`` did not admit: it is
widened with that third case. On SQLite the CHECK's text is edited as in 0003 (no byte
of a stored row changes; the edit is checked by ``PRAGMA integrity_check``).

Revision ID: 0007
Revises: 0006
"""

from collections.abc import Sequence

from alembic import op
from sqlalchemy import text

revision: str = "0007"
down_revision: str | Sequence[str] | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

CONSTRAINT = "ck_steps_executed_matches_decision"
OLD_CHECK = (
    "(intervened AND human_action IS NOT NULL AND executed_action = human_action)"
    " OR (NOT intervened AND executed_action = agent_action)"
)
NEW_CHECK = (
    OLD_CHECK + " OR (query_answer = 'demonstrated' AND NOT intervened"
    " AND human_action IS NOT NULL AND executed_action = human_action)"
)
COLUMNS = (
    ("query_rule", "VARCHAR(16)", None),
    ("query_score", "FLOAT", None),
    (
        "query_probability",
        "FLOAT",
        "query_probability > 0 AND query_probability <= 1",
    ),
    ("query_answer", "VARCHAR(16)", "query_answer IN ('demonstrated', 'skipped')"),
    ("query_latency_ms", "FLOAT", None),
)


def _sqlite_rewrite_check(old: str, new: str) -> None:
    conn = op.get_bind()
    ddl = conn.execute(
        text("SELECT sql FROM sqlite_master WHERE type = 'table' AND name = 'steps'")
    ).scalar_one()
    if ddl.count(old) != 1:
        raise RuntimeError(f"steps DDL does not hold {old!r} exactly once; refusing to edit it")
    version = int(conn.execute(text("PRAGMA schema_version")).scalar_one())
    conn.execute(text("PRAGMA writable_schema = ON"))
    conn.execute(
        text("UPDATE sqlite_master SET sql = :sql WHERE type = 'table' AND name = 'steps'"),
        {"sql": ddl.replace(old, new)},
    )
    conn.execute(text(f"PRAGMA schema_version = {version + 1}"))
    conn.execute(text("PRAGMA writable_schema = OFF"))
    result = conn.execute(text("PRAGMA integrity_check")).scalar_one()
    if result != "ok":
        raise RuntimeError(f"integrity check failed after editing {CONSTRAINT}: {result}")


def _replace_check(old: str, new: str) -> None:
    if op.get_context().dialect.name == "sqlite":
        _sqlite_rewrite_check(f"CHECK ({old})", f"CHECK ({new})")
    else:
        op.execute(f"ALTER TABLE steps DROP CONSTRAINT {CONSTRAINT}")
        op.execute(f"ALTER TABLE steps ADD CONSTRAINT {CONSTRAINT} CHECK ({new})")


def upgrade() -> None:
    """Add the query columns (with their CHECKs), then widen the executed-action CHECK."""
    for name, sql_type, check in COLUMNS:
        constraint = f" CONSTRAINT ck_steps_{name} CHECK ({check})" if check else ""
        op.execute(f"ALTER TABLE steps ADD COLUMN {name} {sql_type}{constraint}")
    _replace_check(OLD_CHECK, NEW_CHECK)


def downgrade() -> None:
    """Refused while a query is stored (its answer would be lost); else the reverse."""
    asked = op.get_bind().execute(text("SELECT count(*) FROM steps WHERE query_rule IS NOT NULL"))
    if int(asked.scalar_one()):
        raise RuntimeError("cannot downgrade below 0007: steps asked as queries are stored")
    _replace_check(NEW_CHECK, OLD_CHECK)
    for name, _sql_type, _check in reversed(COLUMNS):
        op.execute(f"ALTER TABLE steps DROP COLUMN {name}")
