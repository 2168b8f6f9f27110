"""A job worker: claims jobs, keeps their lease alive while they run, and records the outcome.

Any number run against one PostgreSQL database (``shelfscan worker``); on SQLite ``shelfscan serve``
runs one in a thread (``shelfscan.flows.workers`` builds them with every job kind). A job that raises is retried with backoff until its attempts are used up;
bad input (a 4xx :class:`~shelfscan.errors.ShelfscanError`) fails at once, since retrying cannot help.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import traceback
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field

from sqlalchemy import Engine

from shelfscan.config import Settings
from shelfscan.errors import ShelfscanError
from shelfscan.jobs import queue
from shelfscan.jobs.kinds import Handler, load_kinds
from shelfscan.observability.metrics import JOB_SECONDS, JOBS_FINISHED

log = logging.getLogger("shelfscan.worker")


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"


class _Heartbeat(threading.Thread):
    """Renews a lease every third of its length until stopped; notes when the lease was lost."""

    def __init__(self, engine: Engine, job_id: int, owner: str, lease_s: float) -> None:
        super().__init__(name=f"lease-{job_id}", daemon=True)
        self.engine, self.job_id, self.owner, self.lease_s = engine, job_id, owner, lease_s
        self.stopped = threading.Event()
        self.lost = False

    def run(self) -> None:
        while not self.stopped.wait(self.lease_s / 3.0):
            try:
                if not queue.renew(self.engine, self.job_id, self.owner, self.lease_s):
                    self.lost = True
                    log.warning("lease lost", extra={"job_id": self.job_id, "worker": self.owner})
                    return
            except Exception as exc:  # a database blip: try again on the next beat
                log.warning("lease renewal failed", extra={"job_id": self.job_id, "error": str(exc)})


@dataclass
class Worker:
    engine: Engine
    settings: Settings
    name: str = field(default_factory=worker_name)
    stop: threading.Event = field(default_factory=threading.Event)
    #: what it runs; None: only the kinds of ``settings.job_kind_modules``
    kinds: dict[str, Handler] | None = None
    #: called between jobs (the service passes the nightly scheduler)
    tick: Callable[[Engine, Settings], object] | None = None
    #: only the children of this job (``shelfscan localize`` working through its own shards)
    parent_pk: int | None = None

    def __post_init__(self) -> None:
        if self.kinds is None:
            self.kinds = load_kinds(self.settings)

    def run(self, *, burst: bool = False) -> int:
        """Work until stopped (or, with ``burst``, until nothing is runnable). Returns jobs run."""
        done = 0
        log.info("worker started", extra={"worker": self.name, "kinds": sorted(self.kinds or {})})
        while not self.stop.is_set():
            try:
                if self.tick is not None:
                    self.tick(self.engine, self.settings)
                ran = self.run_one()
            except Exception as exc:  # the database went away: wait and carry on
                log.error("worker loop error", extra={"worker": self.name, "error": str(exc)})
                ran = False
            if ran:
                done += 1
                continue
            if burst:
                break
            self.stop.wait(self.settings.job_poll_s)
        log.info("worker stopped", extra={"worker": self.name, "jobs_run": done})
        return done

    def run_one(self) -> bool:
        """Claim and run one job; False when there was none."""
        job = queue.claim(
            self.engine,
            self.name,
            self.settings.job_lease_s,
            kinds=sorted(self.kinds or {}),
            parent_pk=self.parent_pk,
        )
        if job is None:
            return False
        context = {"job_id": job.id, "kind": job.kind, "attempt": job.attempts, "worker": self.name}
        log.info("job started", extra=context)
        heartbeat = _Heartbeat(self.engine, job.id, self.name, self.settings.job_lease_s)
        heartbeat.start()
        timer = JOB_SECONDS.labels(kind=job.kind).time()
        try:
            result = (self.kinds or {})[job.kind](self.engine, job, self.settings)
        except Exception as exc:
            heartbeat.stopped.set()
            heartbeat.join()
            permanent = isinstance(exc, ShelfscanError) and exc.status_code < 500
            message = str(exc) if isinstance(exc, ShelfscanError) else f"{type(exc).__name__}: {exc}"
            state = queue.fail(
                self.engine, job, self.name, message, self.settings.job_backoff_s, retry=not permanent
            )
            timer.stop()
            JOBS_FINISHED.labels(kind=job.kind, state=state or "lost").inc()
            log.warning(
                "job failed",
                extra={
                    **context,
                    "error": message,
                    "state": state,
                    "traceback": traceback.format_exc(limit=5),
                },
            )
            return True
        heartbeat.stopped.set()
        heartbeat.join()
        timer.stop()
        parked = False
        if isinstance(result, queue.Recorded):  # the handler recorded its outcome with its work
            kept, parked = result.kept, result.parked
        else:
            kept = queue.succeed(self.engine, job.id, self.name, result)
        outcome = ("waiting" if parked else "succeeded") if kept else "lost"
        JOBS_FINISHED.labels(kind=job.kind, state=outcome).inc()
        if kept:
            # a parent that queued its shards has not succeeded yet: its last shard queues it again
            log.info("job waiting for its children" if parked else "job succeeded", extra=context)
        else:
            log.warning(
                "job finished after its lease was taken over; the new holder records it", extra=context
            )
        return True
