"""The console's sign-in: a read-scope API token kept in an HttpOnly, SameSite=Strict cookie, and
the CSRF tokens of the console's forms.

The cookie holds the token itself, so revoking the token (``shelfscan token revoke``) signs the
browser out within ``token_cache_s``, and any number of server processes accept it without a
shared session store. A form that changes state carries ``csrf``, an HMAC of the session token:
a cross-site page can neither read the cookie nor compute it. The sign-in form is protected the
same way by a random value in a second cookie (double submit), so another site cannot sign a
browser in under a token of its choosing.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets

from fastapi import Request
from starlette.responses import Response

from shelfscan.api.deps import authenticate
from shelfscan.auth.service import AuthError, Principal

SESSION_COOKIE = "shelfscan_console"
SIGN_IN_COOKIE = "shelfscan_console_sign_in"
COOKIE_PATH = "/console"
#: the scope a console session needs (``admin`` admits it too)
SCOPE = "read"


def csrf_token(session_token: str) -> str:
    return hmac.new(session_token.encode(), b"shelfscan console csrf", hashlib.sha256).hexdigest()


def same(a: str | None, b: str | None) -> bool:
    return bool(a) and bool(b) and hmac.compare_digest(str(a), str(b))


def new_sign_in_nonce() -> str:
    return secrets.token_urlsafe(24)


def _set(response: Response, request: Request, name: str, value: str) -> None:
    response.set_cookie(
        name,
        value,
        path=COOKIE_PATH,
        httponly=True,
        samesite="strict",
        secure=request.url.scheme == "https",
    )


def set_session(response: Response, request: Request, token: str) -> None:
    _set(response, request, SESSION_COOKIE, token)
    response.delete_cookie(SIGN_IN_COOKIE, path=COOKIE_PATH)


def set_sign_in_nonce(response: Response, request: Request, nonce: str) -> None:
    _set(response, request, SIGN_IN_COOKIE, nonce)


def clear_session(response: Response) -> None:
    response.delete_cookie(SESSION_COOKIE, path=COOKIE_PATH)


async def session_principal(request: Request) -> tuple[Principal, str] | None:
    """The signed-in principal and its token, or None (no cookie, a bad or revoked token, or one
    without the read scope)."""
    token = request.cookies.get(SESSION_COOKIE)
    if not token:
        return None
    try:
        principal = await authenticate(request, token)
    except AuthError:
        return None
    return (principal, token) if principal.allows(SCOPE) else None


def same_origin(request: Request) -> bool:
    """False when the browser says the request comes from another origin."""
    origin = request.headers.get("origin")
    return origin is None or origin == f"{request.url.scheme}://{request.url.netloc}"
