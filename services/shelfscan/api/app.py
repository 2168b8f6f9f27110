"""The HTTP API: ``create_app(settings)`` builds it; nothing connects until the lifespan starts."""

from __future__ import annotations

import logging
import re
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute
from sqlalchemy import Engine
from sqlalchemy.exc import DataError, InterfaceError, OperationalError
from starlette.exceptions import HTTPException as StarletteHTTPException

from shelfscan.api import docs_pages, openapi
from shelfscan.api.body_guard import BodyGuard
from shelfscan.api.deps import TokenCache
from shelfscan.api.middleware import RequestContext
from shelfscan.config import Settings, get_settings
from shelfscan.errors import ShelfscanError

log = logging.getLogger("shelfscan.api")


def allowed_methods(app: FastAPI, path: str) -> list[str]:
    """Every documented method at ``path``; a static path beats a templated one that also matches.

    Read from the OpenAPI document, which lists every route (included routers too), and from the
    console's router, whose pages are not in it.
    """
    matching = []
    for template, item in app.openapi()["paths"].items():
        pattern = "^" + re.sub(r"\\{[^}]+\\}", "[^/]+", re.escape(template)) + "$"
        if re.match(pattern, path):
            matching.append((template, item))
    static = [(t, item) for t, item in matching if "{" not in t]
    methods = {m.upper() for _, item in (static or matching) for m in item}
    # the web console's routes are kept out of the schema: they answer for themselves
    from shelfscan.api.routers.console import router as console_router

    methods |= {
        m
        for route in console_router.routes
        if isinstance(route, APIRoute) and route.path_regex.match(path)
        for m in route.methods
    }
    return sorted(methods | ({"HEAD"} if "GET" in methods else set()))


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        from shelfscan.api.routers.passes import clean_stale_spool
        from shelfscan.db.engine import is_sqlite, open_engine, session_factory

        stale = clean_stale_spool(settings.upload_dir)
        if stale:
            log.info("removed stale upload spool files", extra={"files": stale})
        engine = open_engine(settings.database_url)
        app.state.engine = engine
        app.state.sessions = session_factory(engine)
        app.state.reader = reader_engine(engine)
        app.state.locator = None
        if engine.dialect.name == "postgresql":
            from shelfscan.inventory.fetch_pg import AsyncLocator, compile_for_postgresql
            from shelfscan.inventory.locate import BY_ITEM_ID

            app.state.locator = AsyncLocator(engine.url, compile_for_postgresql(BY_ITEM_ID))
        worker = thread = None
        run_worker = settings.serve_worker if settings.serve_worker is not None else is_sqlite(engine)
        if run_worker:
            from shelfscan.flows.workers import start_in_thread

            worker, thread = start_in_thread(engine, settings)
        log.info(
            "api started",
            extra={
                "database": engine.url.render_as_string(hide_password=True),
                "in_process_worker": bool(run_worker),
            },
        )
        try:
            yield
        finally:
            if worker is not None and thread is not None:
                worker.stop.set()
                thread.join(timeout=settings.job_lease_s)
            if app.state.locator is not None:
                await app.state.locator.close()
            app.state.reader.dispose()
            engine.dispose()

    app = FastAPI(
        title="shelfscan",
        version="1",
        lifespan=lifespan,
        description="Where every RFID-tagged item in the warehouse is, from robot passes.",
        docs_url=None,
        redoc_url=None,
        # FastAPI's own OpenTelemetry hooks asked the global providers on every request; the
        # service's metrics (/metrics) and request log are its own (docs/service.md).
        telemetry={"tracing": False, "metrics": False, "logs": False},
    )
    app.state.settings = settings
    openapi.install(app)
    docs_pages.install(app)
    app.state.token_cache = TokenCache(settings.token_cache_s)

    @app.exception_handler(ShelfscanError)
    async def shelfscan_error(request: Request, exc: ShelfscanError) -> JSONResponse:
        headers = {"WWW-Authenticate": "Bearer"} if exc.status_code == 401 else None
        return JSONResponse({"detail": exc.message}, status_code=exc.status_code, headers=headers)

    # An exception no handler takes becomes a 500 in RequestContext, which still knows the request id.

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        headers = dict(exc.headers or {})
        if exc.status_code == 405:
            # Starlette names only the methods of the first route whose path matched; a resource
            # served by several routes (GET and POST as two) must list them all
            headers["Allow"] = ", ".join(allowed_methods(app, request.url.path))
        return JSONResponse({"detail": exc.detail}, status_code=exc.status_code, headers=headers or None)

    @app.exception_handler(OperationalError)
    @app.exception_handler(InterfaceError)
    async def database_unavailable(request: Request, exc: Exception) -> JSONResponse:
        # The database went away after start (a restart, a failover): the client should retry.
        log.warning("database unavailable", extra={"path": request.url.path, "error": type(exc).__name__})
        return JSONResponse(
            {"detail": "the database is unavailable; retry shortly"},
            status_code=503,
            headers={"Retry-After": "5"},
        )

    @app.exception_handler(DataError)
    async def data_error(request: Request, exc: DataError) -> JSONResponse:
        # The database refused a value the routes let through (a NUL byte in text, an integer
        # beyond its column): bad input, not a server fault.
        log.info("value refused by the database", extra={"path": request.url.path, "error": str(exc.orig)})
        return JSONResponse(
            {"detail": "a value in the request is out of range or contains a NUL byte"}, status_code=422
        )

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = exc.errors()
        parts = []
        for err in errors:
            where = ".".join(str(p) for p in err.get("loc", ()))
            parts.append(f"{where}: {err.get('msg')}")
        return JSONResponse(
            {
                "detail": "; ".join(parts) or "invalid request",
                "errors": [{"loc": list(e.get("loc", ())), "msg": e.get("msg")} for e in errors],
            },
            status_code=422,
        )

    from shelfscan.api.routers import (
        console,
        coverage,
        epcis,
        health,
        inventory,
        jobs,
        layout,
        passes,
        plugins,
        reports,
    )

    # Routes are matched in order: fetch-location, the busiest by far, comes first.
    app.include_router(inventory.router, prefix="/v1")
    app.include_router(health.router)
    for router in (
        passes.router,
        passes.poses_router,
        jobs.router,
        reports.router,
        epcis.router,
        coverage.router,
        layout.router,
        plugins.router,
    ):
        app.include_router(router, prefix="/v1")
    console.install(app)
    app.router.routes[0:0] = inventory.FAST_LANES
    app.add_middleware(BodyGuard)
    app.add_middleware(RequestContext, access_log=settings.access_log)
    return app


def app_from_environment() -> FastAPI:
    """The app for a process started by uvicorn itself (``serve --processes N``): settings from the environment."""
    from shelfscan.observability.logging import configure

    settings = get_settings()
    configure(settings.log_level)
    return create_app(settings)


def reader_engine(engine: Engine) -> Engine:
    """The engine of one-statement reads (fetch-location): autocommit, so no BEGIN/COMMIT trips.

    On PostgreSQL it has its own pool without a ping on checkout, which would double the round
    trips of a fetch; after a database restart the first request on a dead connection fails and
    SQLAlchemy then discards the whole pool, so the next ones reconnect.
    """
    from sqlalchemy import create_engine

    if engine.dialect.name == "sqlite":
        return engine.execution_options(isolation_level="AUTOCOMMIT")
    return create_engine(
        engine.url, isolation_level="AUTOCOMMIT", pool_size=20, max_overflow=20, pool_recycle=300
    )
