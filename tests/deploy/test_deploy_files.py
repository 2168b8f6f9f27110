"""The deployment files agree with the code: every setting they set exists, every command they run
parses, and every file is documented. (Their syntax is checked by deploy/check.)"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import click
import pytest
from shelfscan.cli.main import cli
from shelfscan.config import Settings
from shelfscan.observability.metrics import JOBS_IN_QUEUE

# PyYAML comes with deploy/check's tools; deploy/check runs this file again once they are installed.
yaml = pytest.importorskip(
    "yaml", reason="PyYAML is not installed (deploy/check installs it and runs this file)"
)

REPO = Path(__file__).resolve().parents[2]
DEPLOY = REPO / "deploy"
DOCS = REPO / "docs"

#: Variables the deployment files use that are not settings: read by the migrations driver, or
#: only by compose and the units themselves.
NOT_SETTINGS = {
    "SHELFSCAN_MIGRATIONS_DIR",
    "SHELFSCAN_IMAGE",
    "SHELFSCAN_HTTP_BIND",
    "SHELFSCAN_HTTP_PORT",
    "SHELFSCAN_HTTP_HOST",
}


def _deploy_texts() -> dict[str, str]:
    files = [p for p in DEPLOY.rglob("*") if p.is_file() and p.suffix not in (".py",) and p.name != "check"]
    return {str(p.relative_to(REPO)): p.read_text() for p in files}


def test_every_shelfscan_variable_is_a_setting():
    fields = {f"SHELFSCAN_{name.upper()}" for name in Settings.model_fields}
    texts = {
        **_deploy_texts(),
        "docs/deployment.md": (DOCS / "deployment.md").read_text(),
        "docs/operations.md": (DOCS / "operations.md").read_text(),
    }
    unknown = sorted(
        {
            (where, var)
            for where, text in texts.items()
            for var in re.findall(r"\bSHELFSCAN_[A-Z0-9_]+\b", text)
            if var not in fields and var not in NOT_SETTINGS and not var.startswith("SHELFSCAN_TEST_")
        }
    )
    assert unknown == []


def test_every_deploy_file_is_documented():
    doc = (DOCS / "deployment.md").read_text()
    for path in DEPLOY.rglob("*"):
        if path.is_file() and "__pycache__" not in path.parts:
            assert path.name in doc, (
                f"deploy/{path.relative_to(DEPLOY)} is not mentioned in docs/deployment.md"
            )


def _commands() -> list[tuple[str, list[str]]]:
    found: list[tuple[str, list[str]]] = []
    env = {"SHELFSCAN_HTTP_HOST": "127.0.0.1", "SHELFSCAN_HTTP_PORT": "8000"}
    for unit in (DEPLOY / "systemd").glob("*.service"):
        for line in unit.read_text().splitlines():
            if line.startswith("ExecStart="):
                words = shlex.split(re.sub(r"\$\{(\w+)\}", lambda m: env[m.group(1)], line.split("=", 1)[1]))
                assert words[0] == "/opt/shelfscan/bin/shelfscan", unit.name
                found.append((unit.name, words[1:]))
    compose = yaml.safe_load((DEPLOY / "compose.yaml").read_text())
    for name, service in compose["services"].items():
        if "command" in service and name != "db":
            found.append((f"compose {name}", service["command"]))
    for manifest in (DEPLOY / "k8s").glob("*.yaml"):
        for doc in yaml.safe_load_all(manifest.read_text()):
            if not isinstance(doc, dict):
                continue
            spec = doc.get("spec", {})
            pod = spec.get("jobTemplate", {}).get("spec", {}) if doc.get("kind") == "CronJob" else spec
            for container in pod.get("template", {}).get("spec", {}).get("containers", []):
                found.append((f"{manifest.name} {container['name']}", container["args"]))
    dockerfile = (DEPLOY / "docker" / "Dockerfile").read_text()
    found.append(
        ("Dockerfile CMD", yaml.safe_load(re.search(r"^CMD (.*)$", dockerfile, re.MULTILINE).group(1)))
    )
    return found


@pytest.mark.parametrize("where, args", _commands(), ids=lambda v: v if isinstance(v, str) else None)
def test_every_command_the_deployment_runs_parses(where, args):
    ctx = cli.make_context("shelfscan", list(args), resilient_parsing=False)
    command = cli.get_command(ctx, args[0])
    assert command is not None, f"{where}: shelfscan has no command {args[0]!r}"
    try:
        command.make_context(args[0], list(args[1:]), parent=ctx)
    except click.UsageError as exc:
        raise AssertionError(f"{where}: shelfscan {' '.join(args)}: {exc}") from exc


def test_the_four_roles_are_all_deployed():
    runs = {tuple(args[:1]) for _, args in _commands()}
    assert {("migrate",), ("serve",), ("worker",), ("nightly",)} <= runs


def _manifests(folder: str) -> list[dict]:
    return [
        doc
        for path in sorted((DEPLOY / folder).glob("*.yaml"))
        for doc in yaml.safe_load_all(path.read_text())
        if isinstance(doc, dict) and "kind" in doc and doc["kind"] != "Kustomization"
    ]


def _exported_job_states() -> set[str]:
    """The states the /metrics route sets on the queue gauge (api/routers/health.py)."""
    source = (REPO / "services" / "shelfscan" / "api" / "routers" / "health.py").read_text()
    loop = re.search(r"for state in \(([^)]*)\):\s*\n\s*JOBS_IN_QUEUE", source)
    assert loop is not None, "health.py no longer sets JOBS_IN_QUEUE per state in a loop: update this test"
    return set(re.findall(r'"(\w+)"', loop.group(1)))


def test_the_autoscalers_scale_the_worker_deployment_on_the_exported_queue_depth():
    workers = {d["metadata"]["name"] for d in _manifests("k8s") if d["kind"] == "Deployment"}
    scalers = {d["kind"]: d for d in _manifests("k8s-autoscaling")}
    assert set(scalers) == {"ScaledObject", "HorizontalPodAutoscaler"}
    states = _exported_job_states()
    for kind, doc in scalers.items():
        spec = doc["spec"]
        target = spec["scaleTargetRef"]
        assert (target["kind"], target["name"]) == ("Deployment", "shelfscan-worker"), kind
        assert target["name"] in workers, kind
        lo, hi = (
            (spec["minReplicaCount"], spec["maxReplicaCount"])
            if kind == "ScaledObject"
            else (spec["minReplicas"], spec["maxReplicas"])
        )
        assert 1 <= lo < hi, kind
    (trigger,) = scalers["ScaledObject"]["spec"]["triggers"]
    query = trigger["metadata"]["query"]
    assert set(re.findall(r"\b(shelfscan_\w+)\{", query)) == {JOBS_IN_QUEUE.name}
    assert set(re.findall(r'state="(\w+)"', query)) <= states
    (metric,) = scalers["HorizontalPodAutoscaler"]["spec"]["metrics"]
    assert metric["external"]["metric"]["name"] == JOBS_IN_QUEUE.name
    (selector,) = metric["external"]["metric"]["selector"]["matchExpressions"]
    assert selector["key"] == "state" and set(selector["values"]) <= states


def test_the_autoscaling_overlay_hands_the_replica_count_to_the_autoscaler():
    overlay = yaml.safe_load((DEPLOY / "k8s-autoscaling" / "kustomization.yaml").read_text())
    assert "../k8s" in overlay["resources"]
    listed = set(overlay["resources"]) - {"../k8s"}
    assert listed == {"worker-scaledobject.yaml"}, "the overlay applies exactly one autoscaler"
    (patch,) = [p for p in overlay["patches"] if p["target"]["name"] == "shelfscan-worker"]
    assert {"op": "remove", "path": "/spec/replicas"} in yaml.safe_load(patch["patch"])
    worker = next(d for d in _manifests("k8s") if d["metadata"]["name"] == "shelfscan-worker")
    assert "replicas" in worker["spec"], "the base sets replicas, which the overlay removes"
