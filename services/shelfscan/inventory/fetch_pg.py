"""Fetch-location on PostgreSQL without a thread hop: the hot path of the picking robots.

Measured at 10^6 items and 50 clients (tests/benchmarks/bench_fetch.py), handing each request to the
thread pool and through SQLAlchemy's connection checkout cost more server CPU than everything else
together; psycopg's own async cursor then still cost about 145 us of CPU per query (registering and
unregistering the socket with the event loop and building a future and a timer on every wait), where
the statement itself costs PostgreSQL about 120 us. So this lane talks to libpq directly: each of a
few connections prepares the fetch statement once, keeps its socket registered with the event loop
for its lifetime, and a fetch is one ``send_query_prepared`` and one wake-up when the answer is there
(about 60 us of client CPU, tests/benchmarks/bench_fetch_layers.py). Rows come back in binary and
are decoded by psycopg's own loaders, so values are what the other paths give.

Whatever it cannot answer (an EPC, an unknown id), and any failure of its own (the database gone,
a value PostgreSQL refuses), goes to the general path in ``inventory.locate``, which answers or
maps the error as every other route does; a lane that failed is closed, never reused.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

import psycopg
from psycopg import pq
from psycopg.adapt import Transformer
from sqlalchemy.dialects import postgresql
from sqlalchemy.engine import URL

log = logging.getLogger("shelfscan.api")

#: The prepared statement's name on each connection.
STATEMENT = b"shelfscan_fetch_location"


class _Lane:
    """One connection, its socket registered with the loop, used by one fetch at a time."""

    def __init__(self, conn: psycopg.AsyncConnection[Any]) -> None:
        self.conn = conn
        self.pgconn = conn.pgconn
        self.pgconn.nonblocking = 1
        self.fd = self.pgconn.socket
        self.transformer = Transformer(conn)
        self.names: list[str] | None = None
        self.broken: Exception | None = None
        self.waiter: asyncio.Future[None] | None = None
        self.loop = asyncio.get_running_loop()
        self.loop.add_reader(self.fd, self._readable)

    def _readable(self) -> None:
        # Input is consumed whenever it arrives, idle or not: a notice or a parameter change between
        # fetches must not leave the socket readable, and a closed one must stop calling back.
        try:
            self.pgconn.consume_input()
        except Exception as exc:  # the server went away: psycopg's OperationalError
            self.broken = exc
            self.loop.remove_reader(self.fd)
        waiter = self.waiter
        if waiter is not None and not waiter.done():
            waiter.set_result(None)

    async def fetch(self, key: str) -> dict[str, Any] | None:
        pgconn = self.pgconn
        pgconn.send_query_prepared(STATEMENT, [key.encode("utf-8", "surrogateescape")], result_format=1)
        while pgconn.flush():  # a few hundred bytes: the socket takes them at once, short of trouble
            await asyncio.sleep(0.001)
        results = []
        while True:
            if self.broken is not None:
                raise self.broken
            while not pgconn.is_busy():
                result = pgconn.get_result()
                if result is None:
                    return self._row(results)
                results.append(result)
            self.waiter = self.loop.create_future()
            try:
                await self.waiter
            finally:
                self.waiter = None

    def _row(self, results: list[pq.abc.PGresult]) -> dict[str, Any] | None:
        if len(results) != 1 or results[0].status != pq.ExecStatus.TUPLES_OK:
            message = results[-1].error_message.decode(errors="replace") if results else "no result"
            raise psycopg.DatabaseError(f"fetch-location statement failed: {message}")
        result = results[0]
        if result.ntuples == 0:
            return None
        if self.names is None:
            self.names = [(result.fname(i) or b"").decode() for i in range(result.nfields)]
        self.transformer.set_pgresult(result)
        return dict(zip(self.names, self.transformer.load_row(0, tuple), strict=True))

    async def close(self) -> None:
        if self.broken is None:
            self.loop.remove_reader(self.fd)
        await self.conn.close()


class AsyncLocator:
    def __init__(self, url: URL, sql: str, *, size: int = 8) -> None:
        # libpq takes the SQLAlchemy URL once the driver suffix is gone.
        self.conninfo = url.set(drivername="postgresql").render_as_string(hide_password=False)
        if sql.count("%(key)s") != 1 or sql.count("%(") != 1:
            raise ValueError("the fetch statement must have exactly one parameter, key")
        self.prepare_sql = f"PREPARE {STATEMENT.decode()} (text) AS " + sql.replace("%(key)s", "$1")
        self._slots = asyncio.Semaphore(size)
        self._idle: list[_Lane] = []

    async def fetch(self, key: str) -> dict[str, Any] | None:
        """The location row of item ``key``, or None: no such item here, or this lane could not
        tell (the caller then asks the general path)."""
        async with self._slots:
            lane = None
            try:
                lane = await self._lane()
                row = await lane.fetch(key)
            except Exception as exc:
                log.warning("fetch lane failed; the general path answers", extra={"error": repr(exc)[:200]})
                if lane is not None:
                    await self._discard(lane)
                return None
            except BaseException:
                # Cancelled mid-query: the connection's state is unknown.
                if lane is not None:
                    await self._discard(lane)
                raise
            self._idle.append(lane)
            return row

    async def _lane(self) -> _Lane:
        while self._idle:
            lane = self._idle.pop()
            if lane.broken is None:
                return lane
            await self._discard(lane)
        conn = await psycopg.AsyncConnection.connect(self.conninfo, autocommit=True)
        try:
            await conn.execute(self.prepare_sql)
        except BaseException:
            await conn.close()
            raise
        return _Lane(conn)

    @staticmethod
    async def _discard(lane: _Lane) -> None:
        try:
            await lane.close()
        except Exception:  # closing a connection that is already gone
            pass

    async def close(self) -> None:
        while self._idle:
            await self._discard(self._idle.pop())


def compile_for_postgresql(statement: Any) -> str:
    return str(statement.compile(dialect=postgresql.psycopg.dialect()))
