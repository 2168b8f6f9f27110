"""The JSON log line's timestamp: formatted once per second, the same text as formatting each time."""

from __future__ import annotations

import json
import logging
import random
from datetime import UTC, datetime

from shelfscan.observability.logging import JsonFormatter


def test_timestamps_match_datetime_formatting_to_the_microsecond_across_seconds():
    formatter, rng = JsonFormatter(), random.Random(7)
    # runs within one second, values that round up into the next one, and jumps back and forth
    times = [1_765_000_000 + rng.random() for _ in range(2000)]
    times += [1_765_000_000.9999996, 1_765_000_001.0000004, 999_999_999.9999995, 0.0]
    times += [rng.uniform(0, 2e9) for _ in range(2000)]
    for t in times:
        assert formatter._timestamp(t) == datetime.fromtimestamp(t, UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ"), t


def test_a_record_is_one_json_object_with_its_extra_fields():
    record = logging.LogRecord("shelfscan.http", logging.INFO, __file__, 1, "request", (), None)
    record.created = 1_765_000_000.25
    record.status = 200
    line = json.loads(JsonFormatter().format(record))
    assert line == {
        "ts": "2025-12-06T05:46:40.250000Z",
        "level": "info",
        "logger": "shelfscan.http",
        "msg": "request",
        "status": 200,
    }
