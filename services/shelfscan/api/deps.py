"""What endpoints depend on: a database session, the settings, and an authorised caller."""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Awaitable, Callable, Iterator
from datetime import date
from typing import Annotated, TypeVar

from fastapi import Depends, Path, Query, Request
from fastapi.concurrency import run_in_threadpool
from pydantic import BeforeValidator
from sqlalchemy import Connection, Engine
from sqlalchemy.orm import Session

from shelfscan.auth.service import AuthError, Principal, ScopeError, digest, verify
from shelfscan.config import Settings

T = TypeVar("T")


def get_engine(request: Request) -> Engine:
    return request.app.state.engine


def get_settings_dep(request: Request) -> Settings:
    return request.app.state.settings


def get_db(request: Request) -> Iterator[Session]:
    """A session per request: committed when the endpoint returns, rolled back when it raises."""
    with request.app.state.sessions() as session, session.begin():
        yield session


#: scope="function": the commit happens before the response is sent, so a client that reads right
#: after a write (POST /v1/jobs, then GET /v1/jobs/{id}) sees it.
SessionDep = Annotated[Session, Depends(get_db, scope="function")]
EngineDep = Annotated[Engine, Depends(get_engine)]
SettingsDep = Annotated[Settings, Depends(get_settings_dep)]

#: Row keys are 4-byte integers on every database: larger ids are a 422, not a database error.
MAX_DB_INT = 2**31 - 1
RowId = Annotated[int, Path(ge=1, le=MAX_DB_INT)]
Offset = Annotated[int, Query(ge=0, le=MAX_DB_INT)]


class TokenCache:
    """Verified tokens by digest for ``token_cache_s`` seconds, so a fetch costs one query, not two."""

    def __init__(self, ttl_s: float) -> None:
        self.ttl_s = ttl_s
        self._entries: dict[str, tuple[float, Principal]] = {}
        self._lock = threading.Lock()

    def get(self, key: str) -> Principal | None:
        with self._lock:
            hit = self._entries.get(key)
        if hit is None or hit[0] < time.monotonic():
            return None
        return hit[1]

    def put(self, key: str, principal: Principal) -> None:
        if self.ttl_s <= 0:
            return
        with self._lock:
            if len(self._entries) > 10_000:
                self._entries.clear()
            self._entries[key] = (time.monotonic() + self.ttl_s, principal)


def bearer_token(header: str | None) -> str:
    """The token of an ``Authorization: Bearer <token>`` header; AuthError when it has none."""
    if not header:
        raise AuthError("no API token: send the header 'Authorization: Bearer <token>'")
    scheme, _, token = header.partition(" ")
    if scheme.lower() != "bearer" or not token.strip():
        raise AuthError("the Authorization header must be 'Bearer <token>'")
    return token.strip()


def verify_early(app, authorization: str) -> None:  # type: ignore[no-untyped-def]
    """Check an ``Authorization`` header before a request body is read (see ``api.body_guard``).

    Raises :class:`AuthError` for a missing or bad token; a good one is cached, so the route's own
    check that follows costs nothing. Scopes are the route's business.
    """
    token = bearer_token(authorization)
    cache: TokenCache = app.state.token_cache
    key = digest(token)
    if cache.get(key) is None:
        with app.state.sessions() as session:
            cache.put(key, verify(session, token))


def _verify(request: Request, token: str) -> Principal:
    with request.app.state.sessions() as session:
        return verify(session, token)


async def authenticate(request: Request, token: str) -> Principal:
    """The principal of ``token`` (from the cache, else the database); AuthError when not valid."""
    cache: TokenCache = request.app.state.token_cache
    key = digest(token)
    principal = cache.get(key)
    if principal is None:
        principal = await run_in_threadpool(_verify, request, token)
        cache.put(key, principal)
    return principal


def require(*any_of: str) -> Callable[..., Awaitable[Principal]]:
    """A dependency admitting a token with any of the scopes ``any_of`` (``admin`` admits all).

    It is async so that a cached token costs no trip through the thread pool.
    """

    async def check(request: Request) -> Principal:
        principal = await authenticate(request, bearer_token(request.headers.get("authorization")))
        if not principal.allows(*any_of):
            raise ScopeError(
                f"this token has scope(s) {', '.join(sorted(principal.scopes))}; "
                f"this endpoint needs {' or '.join(any_of)}"
            )
        request.state.principal = principal
        return principal

    return check


def read_only(request: Request, work: Callable[[Connection], T]) -> T:
    """Run ``work`` on an autocommit connection: one statement is one round trip, no BEGIN/COMMIT."""
    with request.app.state.reader.connect() as connection:
        return work(connection)


ReadAccess = Depends(require("read"))
IngestAccess = Depends(require("ingest"))
AdminAccess = Depends(require("admin"))
ReadOrIngestAccess = Depends(require("read", "ingest"))


def iso_date_only(value: object) -> object:
    """Only ``YYYY-MM-DD``: pydantic alone would also take a number as seconds since 1970
    (``night=0`` as 1970-01-01), which the schema's ``format: date`` does not allow."""
    if isinstance(value, str) and not re.fullmatch(r"[0-9]{4}-[0-9]{2}-[0-9]{2}", value):
        raise ValueError("night must be a date, YYYY-MM-DD")
    return value


#: The ``night`` query parameter of the per-night routes.
Night = Annotated[
    date | None,
    BeforeValidator(iso_date_only),
    Query(description="the night's date, YYYY-MM-DD (the night ending that morning); default today"),
]
