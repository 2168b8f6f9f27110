"""The per-process cache of verified tokens (the server tests run with it off, to test revocation)."""

from __future__ import annotations

from shelfscan.api.deps import TokenCache
from shelfscan.auth.service import Principal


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
