"""Post a finished pass MCAP to the shelfscan API: ``POST {URL}/v1/passes?filename=NAME``.

The body is the file itself (``application/octet-stream``), streamed from disk, as
docs/http-api.md specifies; the token goes in ``Authorization: Bearer``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import httpx

from shelfscan_llrp.errors import UploadError


def post_pass(base_url: str, path: Path, *, token: str | None, timeout_s: float = 60.0) -> Any:
    url = base_url.rstrip("/") + "/v1/passes"
    headers = {
        "Content-Type": "application/octet-stream",
        # Given up front so the file streams with a known length instead of chunked encoding.
        "Content-Length": str(path.stat().st_size),
    }
    if token:
        headers["Authorization"] = f"Bearer {token}"
    try:
        with path.open("rb") as fh:
            response = httpx.post(url, params={"filename": path.name}, content=fh, headers=headers, timeout=timeout_s)
    except httpx.HTTPError as exc:
        raise UploadError(f"upload of {path} to {url} failed: {exc}; the pass is kept in {path}") from None
    if response.status_code >= 300:
        try:
            detail = response.json().get("detail", response.text)
        except ValueError:
            detail = response.text
        detail = " ".join(str(detail).split())[:200]
        raise UploadError(f"{url} answered {response.status_code}: {detail}; the pass is kept in {path}")
    try:
        return response.json()
    except ValueError:
        return {"status_code": response.status_code}
