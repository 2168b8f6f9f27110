"""The web console: server-rendered pages (Jinja2) behind a cookie sign-in, and its static files.

Every page but the sign-in needs a session (``api.console_session``); without one it redirects to
the sign-in, which shows no data. The pages' content comes from ``shelfscan.console.pages``.
"""

from __future__ import annotations

from typing import Annotated, Any
from urllib.parse import quote

from fastapi import APIRouter, Depends, FastAPI, Form, Query, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from fastapi.templating import Jinja2Templates
from starlette.exceptions import HTTPException as StarletteHTTPException

from shelfscan.api import console_session as cs
from shelfscan.api.deps import SessionDep, authenticate
from shelfscan.auth.service import AuthError, Principal
from shelfscan.console import STATIC_DIR, TEMPLATES_DIR, pages
from shelfscan.errors import InputError, NotFoundError
from shelfscan.reports import render

router = APIRouter(prefix="/console", include_in_schema=False)
templates = Jinja2Templates(directory=str(TEMPLATES_DIR))

#: Pages load nothing from elsewhere, run no inline script, and are never framed.
SECURITY_HEADERS = {
    "Content-Security-Policy": (
        "default-src 'none'; style-src 'self'; img-src 'self' data:; script-src 'self'; "
        "form-action 'self'; frame-ancestors 'none'; base-uri 'none'"
    ),
    "X-Frame-Options": "DENY",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "same-origin",
    "Cache-Control": "no-store",
}


class Session:
    def __init__(self, principal: Principal, token: str) -> None:
        self.principal = principal
        self.csrf = cs.csrf_token(token)


async def signed_in(request: Request) -> Session:
    found = await cs.session_principal(request)
    if found is None:
        target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
        raise StarletteHTTPException(
            303, headers={"Location": f"/console/sign-in?next={quote(target, safe='')}", **SECURITY_HEADERS}
        )
    return Session(*found)


SignedIn = Annotated[Session, Depends(signed_in)]


def page(request: Request, name: str, context: dict[str, Any], status_code: int = 200) -> HTMLResponse:
    response = templates.TemplateResponse(request, name, context, status_code=status_code)
    response.headers.update(SECURITY_HEADERS)
    return response


def not_found(request: Request, session: Session | None, message: str) -> HTMLResponse:
    return page(request, "error.html", {"session": session, "message": message}, status_code=404)


def safe_next(target: str | None) -> str:
    """Only a console path (never another host: ``//evil``, ``/\\evil``) is a place to go back to."""
    if (
        target
        and target.startswith("/console/")
        and not target.startswith(("//", "/\\"))
        and "\\" not in target
    ):
        return target
    return "/console/aisles"


@router.get("", include_in_schema=False)
@router.get("/", include_in_schema=False)
async def home() -> RedirectResponse:
    return RedirectResponse("/console/aisles", status_code=303)


@router.get("/sign-in")
async def sign_in_form(request: Request, next: str | None = None) -> HTMLResponse:
    nonce = cs.new_sign_in_nonce()
    response = page(request, "sign_in.html", {"session": None, "nonce": nonce, "next": safe_next(next)})
    cs.set_sign_in_nonce(response, request, nonce)
    return response


@router.post("/sign-in")
async def sign_in(
    request: Request,
    token: Annotated[str, Form(max_length=256)] = "",
    csrf: Annotated[str, Form(max_length=256)] = "",
    next: Annotated[str, Form(max_length=2048)] = "",
) -> Response:
    def again(message: str, status_code: int) -> HTMLResponse:
        nonce = cs.new_sign_in_nonce()
        response = page(
            request,
            "sign_in.html",
            {"session": None, "nonce": nonce, "next": safe_next(next), "error": message},
            status_code=status_code,
        )
        cs.set_sign_in_nonce(response, request, nonce)
        return response

    if not cs.same_origin(request) or not cs.same(csrf, request.cookies.get(cs.SIGN_IN_COOKIE)):
        return again("the sign-in form expired or came from another site; sign in again", 403)
    try:
        principal = await authenticate(request, token.strip())
    except AuthError as exc:
        return again(exc.message, 401)
    if not principal.allows(cs.SCOPE):
        return again(
            f"this token has scope(s) {', '.join(sorted(principal.scopes))}; the console needs read", 403
        )
    response = RedirectResponse(safe_next(next), status_code=303)
    response.headers.update(SECURITY_HEADERS)
    cs.set_session(response, request, token.strip())
    return response


@router.post("/sign-out")
async def sign_out(
    request: Request, session: SignedIn, csrf: Annotated[str, Form(max_length=256)] = ""
) -> Response:
    if not cs.same_origin(request) or not cs.same(csrf, session.csrf):
        return page(
            request,
            "error.html",
            {"session": session, "message": "sign-out refused: the form did not come from this console"},
            status_code=403,
        )
    response = RedirectResponse("/console/sign-in", status_code=303)
    response.headers.update(SECURITY_HEADERS)
    cs.clear_session(response)
    return response


@router.get("/aisles")
def aisles(request: Request, session: SignedIn, db: SessionDep) -> HTMLResponse:
    return page(request, "aisles.html", {"session": session, **pages.aisles_index(db)})


@router.get("/aisles/{aisle_id}")
def aisle(aisle_id: str, request: Request, session: SignedIn, db: SessionDep) -> HTMLResponse:
    try:
        context = pages.aisle_page(db, aisle_id)
    except NotFoundError as exc:
        return not_found(request, session, exc.message)
    return page(request, "aisle.html", {"session": session, **context})


@router.get("/items/{item_id}")
def item(item_id: str, request: Request, session: SignedIn, db: SessionDep) -> HTMLResponse:
    try:
        context = pages.item_page(db, item_id)
    except NotFoundError as exc:
        return not_found(request, session, exc.message)
    return page(request, "item.html", {"session": session, **context})


def _night_filters(
    report_id: int | None, aisle: str | None, status: str | None, min_confidence: str | None
) -> dict[str, Any]:
    if status and status not in pages.NIGHT_STATUSES:
        raise InputError(f"status: {status!r} is not one of {', '.join(pages.NIGHT_STATUSES)}")
    confidence = None
    if min_confidence:
        try:
            confidence = float(min_confidence)
        except ValueError:
            raise InputError(f"min_confidence: {min_confidence!r} is not a number") from None
        if not 0.0 <= confidence <= 1.0:
            raise InputError(f"min_confidence: {confidence:g} is outside [0, 1]")
    return {
        "report_id": report_id,
        "aisle": aisle or None,
        "status": status or None,
        "min_confidence": confidence,
    }


ReportQuery = Annotated[int | None, Query(ge=1, le=2**31 - 1)]
TextQuery = Annotated[str | None, Query(max_length=64)]


@router.get("/night")
def night(
    request: Request,
    session: SignedIn,
    db: SessionDep,
    report_id: ReportQuery = None,
    aisle: TextQuery = None,
    status: TextQuery = None,
    min_confidence: TextQuery = None,
) -> HTMLResponse:
    try:
        filters = _night_filters(report_id, aisle, status, min_confidence)
        context = pages.night_rows(db, **filters)
    except InputError as exc:
        return page(request, "error.html", {"session": session, "message": exc.message}, status_code=422)
    except NotFoundError as exc:
        return not_found(request, session, exc.message)
    query = "&".join(f"{k}={quote(str(v), safe='')}" for k, v in filters.items() if v is not None)
    return page(request, "night.html", {"session": session, "filters": filters, "query": query, **context})


@router.get("/night.csv")
def night_csv(
    request: Request,
    session: SignedIn,
    db: SessionDep,
    report_id: ReportQuery = None,
    aisle: TextQuery = None,
    status: TextQuery = None,
    min_confidence: TextQuery = None,
) -> Response:
    try:
        context = pages.night_rows(db, **_night_filters(report_id, aisle, status, min_confidence))
    except InputError as exc:
        return page(request, "error.html", {"session": session, "message": exc.message}, status_code=422)
    except NotFoundError as exc:
        return not_found(request, session, exc.message)
    period = (context["report"] or {}).get("period") or "live"
    return Response(
        render.to_csv(context["rows"], uncertain=True, status_column=True),
        media_type="text/csv; charset=utf-8",
        headers={**SECURITY_HEADERS, "Content-Disposition": f'attachment; filename="shelfscan-{period}.csv"'},
    )


@router.get("/passes")
def passes(request: Request, session: SignedIn, db: SessionDep) -> HTMLResponse:
    return page(request, "passes.html", {"session": session, **pages.passes_index(db)})


@router.get("/passes/{pass_id}")
def pass_detail(pass_id: str, request: Request, session: SignedIn, db: SessionDep) -> HTMLResponse:
    try:
        context = pages.pass_page(db, pass_id)
    except NotFoundError as exc:
        return not_found(request, session, exc.message)
    return page(request, "pass.html", {"session": session, **context})


def install(app: FastAPI) -> None:
    """Add the console's routes and its static files to ``app``."""
    app.include_router(router)
    app.mount("/console/static", StaticFiles(directory=str(STATIC_DIR)), name="console-static")
