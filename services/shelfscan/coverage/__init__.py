"""Coverage: which slots each pass's antennas looked at, and what that makes of an unread item."""
