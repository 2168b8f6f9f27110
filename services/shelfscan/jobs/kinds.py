"""Job kinds: a handler takes ``(engine, job, settings)`` and returns the result stored on the job;
it must be idempotent, because a job whose worker died is run again.

The queue knows no kind of its own: the built-in ones (``localize``, ``nightly``) are flows, and
``shelfscan.flows.job_kinds`` hands them to :func:`load_kinds`. More kinds come from the modules
named in the ``job_kind_modules`` setting (each defines ``JOB_KINDS``), which is how tests register
their own.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

from sqlalchemy import Engine

from shelfscan.config import Settings
from shelfscan.errors import InputError
from shelfscan.jobs.queue import ClaimedJob, Recorded

#: returns the job's result, or :class:`~shelfscan.jobs.queue.Recorded` when it stored its outcome itself
Handler = Callable[[Engine, ClaimedJob, Settings], "dict[str, Any] | Recorded"]


def plain_result(result: Any) -> dict[str, Any]:
    """A JSON-storable copy of a runner's result (numpy scalars become Python numbers)."""
    import json

    def default(value: Any) -> Any:
        if hasattr(value, "item"):
            return value.item()
        if hasattr(value, "isoformat"):
            return value.isoformat()
        return str(value)

    return json.loads(json.dumps(dict(result), default=default))


def load_kinds(settings: Settings, builtin: Mapping[str, Handler] | None = None) -> dict[str, Handler]:
    """``builtin`` plus the kinds of the modules in ``settings.job_kind_modules``; a clash is an error."""
    kinds = dict(builtin or {})
    for module_name in settings.job_kind_modules:
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            raise InputError(f"setting job_kind_modules: cannot import {module_name!r}: {exc}") from exc
        extra = getattr(module, "JOB_KINDS", None)
        if not isinstance(extra, dict):
            raise InputError(f"setting job_kind_modules: {module_name!r} defines no JOB_KINDS dict")
        clash = sorted(set(extra) & set(kinds))
        if clash:
            raise InputError(f"setting job_kind_modules: {module_name!r} redefines job kind {clash[0]!r}")
        kinds.update(extra)
    return kinds
