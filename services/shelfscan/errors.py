"""One error type for everything a user did wrong or must act on.

The CLI prints ``message`` on one line and exits non-zero; the HTTP app answers ``status_code``
with ``{"detail": message}``. Service functions raise these; they never print or exit.
"""

from __future__ import annotations


class ShelfscanError(Exception):
    status_code: int = 400
    exit_code: int = 1

    def __init__(self, message: str, *, status_code: int | None = None) -> None:
        super().__init__(message)
        self.message = message
        if status_code is not None:
            self.status_code = status_code

    def __str__(self) -> str:
        return self.message


class InputError(ShelfscanError):
    """Bad input: a file, line, field or parameter that is wrong. Nothing was changed."""

    status_code = 422


class NotFoundError(ShelfscanError):
    status_code = 404


class ConflictError(ShelfscanError):
    status_code = 409
