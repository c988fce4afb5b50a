"""API tokens: ``gf_`` + 32 random bytes (URL-safe base64). Only the SHA-256 is stored; a prefix finds it."""

from __future__ import annotations

import hashlib
import secrets

TOKEN_PREFIX = "gf_"
LOOKUP_CHARS = 8
"""Characters after ``gf_`` stored in clear to find the row (48 bits: shown in lists, useless alone)."""


def new_token() -> str:
    return TOKEN_PREFIX + secrets.token_urlsafe(32)


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def lookup_prefix(token: str) -> str | None:
    """The stored prefix of a token, or None if it is not shaped like one of ours."""
    if not token.startswith(TOKEN_PREFIX) or len(token) < len(TOKEN_PREFIX) + LOOKUP_CHARS + 8:
        return None
    return token[: len(TOKEN_PREFIX) + LOOKUP_CHARS]
