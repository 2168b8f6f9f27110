"""What ``shelfscan collect`` fails with; each carries its own exit code for scripts to tell apart."""

from __future__ import annotations

from shelfscan.errors import ShelfscanError


class ReaderUnreachableError(ShelfscanError):
    """No TCP connection to the reader could be made within the retry window."""

    exit_code = 3


class ReaderRefusedError(ShelfscanError):
    """The reader answered a configuration step with an error, or cannot do what was asked."""

    exit_code = 4


class ReaderLostError(ShelfscanError):
    """The connection dropped and did not come back within the retry window."""

    exit_code = 5


class UploadError(ShelfscanError):
    """The finished pass could not be posted to the API (the MCAP is kept)."""

    exit_code = 6
