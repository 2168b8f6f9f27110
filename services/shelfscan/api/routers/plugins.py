from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from shelfscan.api.deps import ReadAccess

router = APIRouter(prefix="/plugins", tags=["plugins"], dependencies=[ReadAccess])


@router.get("")
def list_plugins() -> list[dict[str, Any]]:
    """Installed localization plugins with their version and parameter JSON schema."""
    from shelfscan.localize.registry import describe_plugins

    return describe_plugins()
