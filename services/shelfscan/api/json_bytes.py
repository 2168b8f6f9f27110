"""JSON responses encoded by orjson: the hot routes' answers (fetch-location, its batch form).

Starlette's ``JSONResponse`` runs the standard library's encoder, which at a 1,000-location batch
took longer than the database; orjson writes the same JSON (shortest round-trip floats, UTF-8)
several times faster. A float that is not finite becomes ``null`` instead of a server error.
"""

from __future__ import annotations

from typing import Any

import orjson
from starlette.responses import Response


class OrjsonResponse(Response):
    media_type = "application/json"

    def render(self, content: Any) -> bytes:
        return orjson.dumps(content)
