"""The per-process cache of verified tokens (the server tests run with it off, to test revocation)."""

from __future__ import annotations

import asyncio
from concurrent.futures import ThreadPoolExecutor
from types import SimpleNamespace

import pytest
import shelfscan.api.deps as deps
from shelfscan.api.deps import TokenCache
from shelfscan.auth.service import AuthError, Principal, create_token, revoke
from shelfscan.db.engine import session_factory, session_scope


def test_cache_keeps_a_principal_for_its_ttl_and_none_when_off():
    who = Principal(1, "robot", frozenset({"ingest"}))
    on, off = TokenCache(60), TokenCache(0)
    on.put("digest", who)
    off.put("digest", who)
    assert on.get("digest") is who and on.get("other") is None
    assert off.get("digest") is None


def test_expired_entries_are_not_served():
    cache = TokenCache(-1)  # every entry is already past its time
    cache.ttl_s = -1
    cache._entries["digest"] = (0.0, Principal(1, "x", frozenset({"read"})))
    assert cache.get("digest") is None


def test_admin_scope_admits_everything_and_others_only_themselves():
    admin = Principal(1, "a", frozenset({"admin"}))
    robot = Principal(2, "r", frozenset({"ingest"}))
    assert admin.allows("read") and admin.allows("ingest")
    assert robot.allows("read", "ingest") and not robot.allows("read")


def _run(coroutine):  # type: ignore[no-untyped-def]
    """``asyncio.run`` on a thread of its own: this thread may already run a loop another test left."""
    with ThreadPoolExecutor(1) as pool:
        return pool.submit(asyncio.run, coroutine).result()


def test_a_revoked_token_fails_once_the_cache_bound_has_passed(engine, monkeypatch):
    """Revocation takes effect within ``token_cache_s``: served from the cache until then, refused after."""
    now = [1000.0]
    monkeypatch.setattr(deps.time, "monotonic", lambda: now[0])
    with session_scope(engine) as session:
        clear, record = create_token(session, ["read"], name="picker")
    state = SimpleNamespace(sessions=session_factory(engine), token_cache=deps.TokenCache(10.0))
    request = SimpleNamespace(app=SimpleNamespace(state=state))

    assert _run(deps.authenticate(request, clear)).name == "picker"
    with session_scope(engine) as session:
        revoke(session, record.id)
    now[0] += 9.9  # within the bound: the cached verdict still stands
    assert _run(deps.authenticate(request, clear)).name == "picker"
    now[0] += 0.2  # past it: the database is asked again and says revoked
    with pytest.raises(AuthError, match="revoked"):
        _run(deps.authenticate(request, clear))
