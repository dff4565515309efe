"""People and their credentials; passwords and tokens are stored only as hashes."""

from __future__ import annotations

from datetime import datetime
from enum import StrEnum

from sqlalchemy import Boolean, ForeignKey, Index, String, func
from sqlalchemy.orm import Mapped, mapped_column

from storage.models.base import Base, BigId, UtcDateTime, str_enum, utcnow


class Role(StrEnum):
    OVERSEER = "overseer"
    ANNOTATOR = "annotator"
    ADMIN = "admin"


class User(Base):
    __tablename__ = "users"

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    username: Mapped[str] = mapped_column(String(64), unique=True)
    role: Mapped[Role] = mapped_column(str_enum(Role, "role"))
    # argon2id (pwdlib's PHC string; scrypt before migration 0004, upgraded at the next
    # login), see storage.users; NULL = cannot log in (e.g. an author brought in by an
    # import).
    password_hash: Mapped[str | None] = mapped_column(String(255))
    disabled: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)


# A name is one user whatever its case (migration 0006): ``Admin`` cannot sit beside
# ``admin``, and a login as ``ADMIN`` is ``admin``'s (storage.users.named).
Index("uq_users_username_folded", func.lower(User.username), unique=True)


class ApiToken(Base):
    __tablename__ = "api_tokens"

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(64))
    token_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
    # Every token expires (migration 0004; storage.users.DEFAULT_TOKEN_LIFETIME).
    expires_at: Mapped[datetime] = mapped_column(UtcDateTime)
    # Written at most once per storage.users.LAST_USED_RESOLUTION, not on every request.
    last_used_at: Mapped[datetime | None] = mapped_column(UtcDateTime)
    revoked_at: Mapped[datetime | None] = mapped_column(UtcDateTime)
