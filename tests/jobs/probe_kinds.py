"""Job kinds for the worker tests, registered through the ``job_kind_modules`` setting.

``probe`` appends a line to ``params["log_path"]`` when it starts and when it finishes, so a test
can count real executions independently of the jobs table. ``flaky`` fails until its
``params["fail_times"]`` earlier executions are on record in that file.
"""

from __future__ import annotations

import os
import time
from pathlib import Path


def _note(path: str, line: str) -> None:
    # O_APPEND writes of one short line are atomic across processes.
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, (line + "\n").encode())
    finally:
        os.close(fd)


def probe(engine, job, settings):  # type: ignore[no-untyped-def]
    _note(job.params["log_path"], f"start {job.id} {job.attempts} {os.getpid()}")
    time.sleep(float(job.params.get("sleep_s", 0)))
    _note(job.params["log_path"], f"done {job.id} {job.attempts} {os.getpid()}")
    return {"pid": os.getpid()}


def flaky(engine, job, settings):  # type: ignore[no-untyped-def]
    path = Path(job.params["log_path"])
    before = path.read_text().count(f"try {job.id} ") if path.exists() else 0
    _note(str(path), f"try {job.id} {job.attempts}")
    if before < int(job.params["fail_times"]):
        raise RuntimeError(f"planned failure {before + 1}")
    return {"tries": before + 1}


JOB_KINDS = {"probe": probe, "flaky": flaky}
