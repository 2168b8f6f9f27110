"""What a request body may cost before any route reads it: size, idle time, who sends it, how many at once.

Plain ASGI, in front of the routes:

- a ``/v1`` request that carries a body (POST, PUT, PATCH) must present a token that verifies
  *before* a byte of its body is read, so an unauthenticated client costs no memory or disk;
- its declared ``Content-Length`` must fit the route's limit (pass uploads: ``upload_max_bytes``;
  every JSON body: ``json_max_bytes``), and a body without a length is counted as it arrives;
- a body that stops arriving for ``body_idle_timeout_s`` is dropped with 408, which frees its
  connection and any spool file;
- at most ``upload_max_concurrent`` pass uploads are received at once; beyond that, 503 with
  ``Retry-After``;
- the web console's forms (``/console/...``, no token yet at sign-in) are held to
  ``CONSOLE_FORM_MAX_BYTES`` and the same idle limit.
"""

from __future__ import annotations

import asyncio
from typing import Any

from fastapi.concurrency import run_in_threadpool
from sqlalchemy.exc import InterfaceError, OperationalError
from starlette.exceptions import HTTPException

from shelfscan.api.deps import verify_early
from shelfscan.api.middleware import send_json
from shelfscan.auth.service import AuthError

UPLOAD_PATHS = frozenset({"/v1/passes", "/v1/poses"})
CONSOLE_PREFIX = "/console/"
#: The web console's forms carry a token and a CSRF value: a few hundred bytes.
CONSOLE_FORM_MAX_BYTES = 16 * 1024
BODY_METHODS = frozenset({"POST", "PUT", "PATCH"})


#: After a refusal, up to this much of the body still in flight is read and dropped (never kept), so
#: the client, still sending, reads the answer instead of a reset connection; beyond it, it is cut off.
DRAIN_MAX_BYTES = 128 * 1024**2


async def _drain(receive, max_bytes: int, idle_s: float) -> None:  # type: ignore[no-untyped-def]
    seen = 0
    while seen <= max_bytes:
        try:
            message = await asyncio.wait_for(receive(), timeout=idle_s)
        except TimeoutError:
            return
        if message["type"] != "http.request":
            return
        seen += len(message.get("body", b""))
        if not message.get("more_body", False):
            return


class _Refused(HTTPException):
    """Raised before the app runs (answered here) or from inside its ``receive`` while a route reads
    the body: an HTTPException, so the route's body parsing lets it through to the usual handler."""

    def __init__(self, status: int, detail: str, headers: dict[str, str] | None = None) -> None:
        super().__init__(status_code=status, detail=detail, headers=headers)


async def _answer(send, refused: _Refused) -> None:  # type: ignore[no-untyped-def]
    await send_json(
        send,
        refused.status_code,
        {"detail": refused.detail},
        {"Connection": "close", **(refused.headers or {})},
    )


class BodyGuard:
    def __init__(self, app) -> None:  # type: ignore[no-untyped-def]
        self.app = app
        self._uploads: asyncio.Semaphore | None = None

    async def __call__(self, scope, receive, send) -> None:  # type: ignore[no-untyped-def]
        console = scope["type"] == "http" and scope["path"].startswith(CONSOLE_PREFIX)
        if (
            scope["type"] != "http"
            or scope["method"] not in BODY_METHODS
            or not (scope["path"].startswith("/v1") or console)
        ):
            await self.app(scope, receive, send)
            return
        app = scope["app"]
        settings = app.state.settings
        upload = scope["path"] in UPLOAD_PATHS
        limit = settings.upload_max_bytes if upload else settings.json_max_bytes
        if console:
            limit = CONSOLE_FORM_MAX_BYTES
        headers = dict(scope["headers"])
        started = [False]

        async def send_tracked(message: dict[str, Any]) -> None:
            if message["type"] == "http.response.start":
                started[0] = True
            await send(message)

        try:
            if not console:  # the console's forms are what signs a browser in: no token yet
                await self._authenticate(app, headers)
            declared = headers.get(b"content-length")
            if declared is not None and declared.isdigit() and int(declared) > limit:
                raise _Refused(413, f"body: {int(declared)} bytes exceeds the limit of {limit} bytes")
            guarded = self._guarded_receive(receive, limit, settings.body_idle_timeout_s)
            if not upload:
                await self.app(scope, guarded, send_tracked)
                return
            uploads = self._upload_slots(settings.upload_max_concurrent)
            if uploads.locked():
                raise _Refused(
                    503,
                    f"{settings.upload_max_concurrent} uploads are being received; try again shortly",
                    {"Retry-After": "5"},
                )
            async with uploads:
                await self.app(scope, guarded, send_tracked)
        except _Refused as refused:
            if started[0]:
                raise
            await _answer(send, refused)
            if refused.status_code != 408:
                await _drain(receive, DRAIN_MAX_BYTES, settings.body_idle_timeout_s)

    def _upload_slots(self, n: int) -> asyncio.Semaphore:
        if self._uploads is None:
            self._uploads = asyncio.Semaphore(max(1, n))
        return self._uploads

    async def _authenticate(self, app, headers: dict[bytes, bytes]) -> None:  # type: ignore[no-untyped-def]
        authorization = headers.get(b"authorization", b"").decode("latin-1")
        try:
            await run_in_threadpool(verify_early, app, authorization)
        except AuthError as exc:
            raise _Refused(401, exc.message, {"WWW-Authenticate": "Bearer"}) from exc
        except (OperationalError, InterfaceError) as exc:
            raise _Refused(503, "the database is unavailable; retry shortly", {"Retry-After": "5"}) from exc

    @staticmethod
    def _guarded_receive(receive, limit: int, idle_s: float):  # type: ignore[no-untyped-def]
        received = [0]

        async def guarded() -> dict[str, Any]:
            try:
                message = await asyncio.wait_for(receive(), timeout=idle_s)
            except TimeoutError:
                raise _Refused(408, f"body: no data for {idle_s:g} s; the request was dropped") from None
            if message["type"] == "http.request":
                received[0] += len(message.get("body", b""))
                if received[0] > limit:
                    raise _Refused(413, f"body: more than the limit of {limit} bytes")
            return message

        return guarded
