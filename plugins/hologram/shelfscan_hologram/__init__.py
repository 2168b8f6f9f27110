"""shelfscan's holographic grid-search localizer (the Tagoram-style baseline)."""

__version__ = "0.1.0"
