"""The nightly run: localize what the night's passes still lack, decide the coverage of those that
have none, then make, store and send the misplacement report with its "needs a look" (uncertain)
items and the night's coverage (uncovered slots, share of the site covered).

The night of date ``D`` is as :mod:`shelfscan.reports.nights` defines it. A pass "lacks" a plugin
of ``auto_localize_plugins`` when no localize job of that plugin on it has succeeded.
"""

from __future__ import annotations

import json
import logging
from datetime import date
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, func, select

from shelfscan.config import Settings
from shelfscan.coverage.models import SlotCoverage
from shelfscan.coverage.service import store_pass_coverage
from shelfscan.db.base import utcnow
from shelfscan.db.engine import session_scope
from shelfscan.errors import ShelfscanError
from shelfscan.flows.localize_pass import run_localization
from shelfscan.jobs.models import Job
from shelfscan.jobs.service import create_job, mark_failed, mark_running, mark_succeeded
from shelfscan.observability.progress import board
from shelfscan.passes.models import Pass
from shelfscan.reports.coverage import coverage_summary, night_coverage_report
from shelfscan.reports.epcis import night_document
from shelfscan.reports.models import Report
from shelfscan.reports.nights import night_window, parse_date
from shelfscan.reports.service import misplacement_report, render_report, render_uncertain
from shelfscan.retention.service import prune_configured

log = logging.getLogger("shelfscan.nightly")


class WebhookError(ShelfscanError):
    status_code = 502


def run_nightly(
    engine: Engine,
    settings: Settings,
    *,
    date: str | date | None = None,
    schedule: str = "manual",
    period: str | None = None,
    job_pk: int | None = None,
) -> dict[str, Any]:
    day = parse_date(date)
    period = period or day.isoformat()
    start, end = night_window(day, settings)
    plugins = settings.auto_localize_plugins or ["auto"]
    with session_scope(engine) as session:
        started = func.coalesce(Pass.started_at, Pass.created_at)
        passes = session.execute(
            select(Pass.id, Pass.pass_id)
            .where(started >= start, started < end, Pass.reads_pruned_at.is_(None))
            .order_by(started, Pass.id)
        ).all()
        done = set(
            session.execute(
                select(Job.pass_pk, Job.plugin).where(
                    Job.kind == "localize", Job.state == "succeeded", Job.pass_pk.in_([p for p, _ in passes])
                )
            ).all()
        )
    localized, failures = [], []
    todo = [(pk, pid, plugin) for pk, pid in passes for plugin in plugins if (pk, plugin) not in done]
    # a bar over the night's localizations on a terminal; each one shows its own progress
    with board().task(
        f"nightly {day.isoformat()}", total=len(todo), unit="localizations", lines=False
    ) as task:
        for n, (pass_pk, pass_id, plugin) in enumerate(todo):
            task.update(n)
            with session_scope(engine) as session:
                job = create_job(session, pass_pk=pass_pk, plugin=plugin, params={})
                mark_running(session, job, owner=f"nightly:{job_pk}")
                local_job = job.id
            try:
                result = run_localization(engine, pass_id, plugin, None, job_pk=local_job)
                with session_scope(engine) as session:
                    mark_succeeded(
                        session, session.get(Job, local_job), json.loads(json.dumps(result, default=str))
                    )
                localized.append({"pass_id": pass_id, "plugin": plugin, "job_id": local_job})
            except Exception as exc:  # one bad pass must not keep the report from the others
                with session_scope(engine) as session:
                    mark_failed(session, session.get(Job, local_job), str(exc))
                failures.append(
                    {"pass_id": pass_id, "plugin": plugin, "job_id": local_job, "error": str(exc)}
                )
                log.warning(
                    "nightly localization failed",
                    extra={"pass_id": pass_id, "plugin": plugin, "error": str(exc)},
                )
        task.update(len(todo))

    # passes localized before coverage existed, or whose localization failed: decided from their reads
    with session_scope(engine) as session:
        decided = set(
            session.scalars(
                select(SlotCoverage.pass_pk).where(SlotCoverage.pass_pk.in_([p for p, _ in passes]))
            )
        )
    for pass_pk, pass_id in passes:
        if pass_pk not in decided:
            try:
                with session_scope(engine) as session:
                    store_pass_coverage(session, pass_pk, settings)
            except ShelfscanError as exc:
                log.warning("nightly coverage failed", extra={"pass_id": pass_id, "error": str(exc)})
    with session_scope(engine) as session:
        report = misplacement_report(session)
        coverage = night_coverage_report(session, settings, day, records=False)
    rows, uncertain = report["rows"], report["uncertain"]
    summary = {
        **report["summary"],
        "coverage": coverage_summary(coverage),
        "date": day.isoformat(),
        "passes": [p for _, p in passes],
        "localized": localized,
        "localization_failures": failures,
    }
    # Post first: a failed post fails the run before anything is stored, so a retry starts clean.
    # Retention (docs/operations.md) after the report is stored, so a night is reported before its reads go.

    pruned = prune_configured(engine, settings.reads_retention)
    webhook = None
    if settings.report_webhook_url:
        webhook = _post(
            settings,
            {
                "date": day.isoformat(),
                "schedule": schedule,
                "period": period,
                "summary": summary,
                "rows": rows,
                "uncertain": uncertain,
                "coverage": coverage,
            },
        )
    with session_scope(engine) as session:
        stored = session.scalar(select(Report).where(Report.schedule == schedule, Report.period == period))
        if stored is None:
            stored = Report(schedule=schedule, period=period)
            session.add(stored)
        stored.kind, stored.rows, stored.summary, stored.job_pk = "misplaced", rows, summary, job_pk
        stored.uncertain_rows = uncertain
        stored.status, stored.finished_at, stored.webhook_status = "done", utcnow(), webhook
        session.flush()
        report_id = stored.id
        files = []
        if settings.report_dir:
            folder = Path(settings.report_dir)
            folder.mkdir(parents=True, exist_ok=True)
            for fmt in ("json", "csv", "html"):
                text, _ = render_report(
                    session,
                    fmt,
                    rows,
                    uncertain=uncertain,
                    title=f"misplaced items, night of {day.isoformat()}",
                    coverage=coverage,
                )
                path = folder / f"misplaced-{day.isoformat()}.{fmt}"
                path.write_text(text)
                files.append(str(path))
                text, _ = render_uncertain(
                    session, fmt, uncertain, title=f"items that need a look, night of {day.isoformat()}"
                )
                path = folder / f"uncertain-{day.isoformat()}.{fmt}"
                path.write_text(text)
                files.append(str(path))
            path = folder / f"coverage-{day.isoformat()}.json"
            path.write_text(json.dumps(coverage, indent=1) + "\n")
            files.append(str(path))
            # the night's EPCIS 2.0 events beside the report, for a WMS that takes EPCIS
            path = folder / f"epcis-{day.isoformat()}.jsonld"
            path.write_text(json.dumps(night_document(session, settings, day), indent=1) + "\n")
            files.append(str(path))
    return {
        "report_id": report_id,
        "date": day.isoformat(),
        "passes": len(passes),
        "localized": len(localized),
        "localization_failures": len(failures),
        "misplaced": len(rows),
        "uncertain": len(uncertain),
        "share_covered": coverage["share_covered"],
        "slots_not_covered": len(coverage["slots_not_covered"]),
        "items_missing": len(coverage["items_missing"]),
        "files": files,
        "webhook": webhook,
        "pruned": pruned.as_json() if pruned is not None else None,
    }


def _post(settings: Settings, body: dict[str, Any]) -> str:
    import httpx

    try:
        response = httpx.post(
            settings.report_webhook_url, json=body, timeout=settings.report_webhook_timeout_s
        )  # type: ignore[arg-type]
    except httpx.HTTPError as exc:
        raise WebhookError(
            f"report webhook {settings.report_webhook_url}: {type(exc).__name__}: {exc}"
        ) from exc
    if response.status_code >= 300:
        raise WebhookError(f"report webhook {settings.report_webhook_url} answered {response.status_code}")
    return f"{response.status_code}"
