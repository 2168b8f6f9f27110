"""Per-request id, access log line and metrics, as plain ASGI (no per-request task overhead).

It is also the last line of defence: a request whose path or query holds a NUL byte (which no
identifier contains and PostgreSQL refuses in text) is a 400 before any route sees it, and an
exception no handler took becomes a 500 that still carries the request id in its header, body
and log line.
"""

from __future__ import annotations

import itertools
import json
import logging
import time
import uuid
from urllib.parse import unquote_to_bytes

from shelfscan.observability.logging import request_id
from shelfscan.observability.metrics import HTTP_REQUESTS, HTTP_SECONDS

log = logging.getLogger("shelfscan.http")

#: Methods counted under their own name in metrics; anything else is "other", so a client
#: inventing method names cannot grow the metric's label set.
KNOWN_METHODS = frozenset({"GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"})


#: Request ids: this process's random prefix and a counter, unique across processes without a
#: system call for randomness on every request (uuid4 reads 16 bytes from the kernel each time).
_ID_PREFIX = uuid.uuid4().hex[:16]
_ID_COUNTER = itertools.count()


def new_request_id() -> str:
    return f"{_ID_PREFIX}{next(_ID_COUNTER) & 0xFFFFFFFFFFFFFFFF:016x}"


def _has_nul(scope) -> bool:  # type: ignore[no-untyped-def]
    raw_path = scope.get("raw_path") or scope["path"].encode("utf-8", "surrogateescape")
    query = scope.get("query_string", b"")
    if b"%" not in raw_path and b"%" not in query:  # nothing escaped: the bytes are what they say
        return b"\x00" in raw_path or b"\x00" in query
    return b"\x00" in unquote_to_bytes(raw_path) or b"\x00" in unquote_to_bytes(query)


async def send_json(send, status: int, body: dict, headers: dict[str, str] | None = None) -> None:  # type: ignore[no-untyped-def, type-arg]
    """A whole JSON response on a plain ASGI ``send``: for answers given before any route runs."""
    payload = json.dumps(body).encode()
    extra = [(k.lower().encode("latin-1"), v.encode("latin-1")) for k, v in (headers or {}).items()]
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(payload)).encode()),
                *extra,
            ],
        }
    )
    await send({"type": "http.response.body", "body": payload})


class RequestContext:
    def __init__(self, app, access_log: bool = True) -> None:  # type: ignore[no-untyped-def]
        self.app = app
        self.access_log = access_log
        # The metric children of each (method, route, status): looked up once, not per request.
        self._children: dict[tuple[str, str, int], tuple] = {}  # type: ignore[type-arg]

    async def __call__(self, scope, receive, send) -> None:  # type: ignore[no-untyped-def]
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        incoming = dict(scope["headers"]).get(b"x-request-id")
        rid = incoming.decode("latin-1")[:128] if incoming else new_request_id()
        token = request_id.set(rid)
        started = time.perf_counter()
        status = [500]
        response_started = [False]

        async def send_with_id(message) -> None:  # type: ignore[no-untyped-def]
            if message["type"] == "http.response.start":
                status[0] = message["status"]
                response_started[0] = True
                message["headers"] = [*message.get("headers", []), (b"x-request-id", rid.encode("latin-1"))]
            await send(message)

        try:
            if _has_nul(scope):
                status[0] = 400
                await send_json(
                    send,
                    400,
                    {"detail": "the request path or query contains a NUL byte"},
                    {"X-Request-ID": rid},
                )
                return
            await self.app(scope, receive, send_with_id)
        except Exception as exc:
            log.error("unhandled error", exc_info=exc, extra={"path": scope["path"]})
            if response_started[0]:
                raise
            status[0] = 500
            await send_json(
                send,
                500,
                {"detail": f"internal error (request id {rid}); see the service log"},
                {"X-Request-ID": rid},
            )
        finally:
            elapsed = time.perf_counter() - started
            # The route template, not the raw path, keeps the metric's label set small; its format
            # (``{key}``, not ``{key:path}``) keeps the label a route had before it took slashes.
            route = scope.get("route")
            template = getattr(route, "path_format", None) or getattr(route, "path", None) or "unmatched"
            method = scope["method"] if scope["method"] in KNOWN_METHODS else "other"
            children = self._children.get((method, template, status[0]))
            if children is None:
                children = (
                    HTTP_REQUESTS.labels(method=method, route=template, status=str(status[0])),
                    HTTP_SECONDS.labels(method=method, route=template),
                )
                self._children[(method, template, status[0])] = children
            children[0].inc()
            children[1].observe(elapsed)
            if self.access_log and log.isEnabledFor(logging.INFO):
                # made by hand: Logger.info would walk the stack for a source line no one reads
                log.handle(
                    log.makeRecord(
                        log.name,
                        logging.INFO,
                        __file__,
                        0,
                        "request",
                        (),
                        None,
                        extra={
                            "method": scope["method"],
                            "path": scope["path"],
                            "status": status[0],
                            "duration_ms": round(elapsed * 1000, 2),
                        },
                    )
                )
            request_id.reset(token)
