"""Fetch-location on PostgreSQL without a thread hop: the hot path of the picking robots.

Measured at 10^6 items and 50 clients (tests/benchmarks/bench_fetch.py), handing each request to the
thread pool and through SQLAlchemy's connection checkout cost more server CPU than everything else
together. This answers an item id with one precompiled statement on a small pool of async psycopg
connections in autocommit mode (psycopg prepares it server-side after a few uses). Anything it cannot
answer (an EPC, an unknown id) goes to the general path in ``inventory.locate``.
"""

from __future__ import annotations

import asyncio
from typing import Any

import psycopg
from psycopg.rows import dict_row
from sqlalchemy.dialects import postgresql
from sqlalchemy.engine import URL


class AsyncLocator:
    def __init__(self, url: URL, sql: str, *, size: int = 8) -> None:
        # libpq takes the SQLAlchemy URL once the driver suffix is gone.
        self.conninfo = url.set(drivername="postgresql").render_as_string(hide_password=False)
        self.sql = sql
        self._slots = asyncio.Semaphore(size)
        #: Idle connections, each with its cursor: a cursor is reused, not built per request.
        self._idle: list[tuple[psycopg.AsyncConnection[Any], psycopg.AsyncCursor[dict[str, Any]]]] = []

    async def fetch(self, key: str) -> dict[str, Any] | None:
        async with self._slots:
            try:
                return await self._fetch_on(self._idle.pop() if self._idle else None, key)
            except psycopg.OperationalError:
                # The server restarted or dropped an idle connection: drop the idle ones, retry once afresh.
                while self._idle:
                    await self._idle.pop()[0].close()
                return await self._fetch_on(None, key)

    async def _fetch_on(
        self,
        idle: tuple[psycopg.AsyncConnection[Any], psycopg.AsyncCursor[dict[str, Any]]] | None,
        key: str,
    ) -> dict[str, Any] | None:
        if idle is None:
            conn = await psycopg.AsyncConnection.connect(self.conninfo, autocommit=True)
            # rows by column name, as every other reader of the location query takes them
            idle = (conn, conn.cursor(row_factory=dict_row))
        conn, cursor = idle
        try:
            await cursor.execute(self.sql, {"key": key})
            row = await cursor.fetchone()
        except BaseException:
            # A broken or cancelled connection is never reused.
            await conn.close()
            raise
        self._idle.append(idle)
        return row

    async def close(self) -> None:
        while self._idle:
            await self._idle.pop()[0].close()


def compile_for_postgresql(statement: Any) -> str:
    return str(statement.compile(dialect=postgresql.psycopg.dialect()))
