"""What EPCIS 2.0 requires of a document, checked field by field from the standard's text.

GS1 publishes a JSON schema for EPCIS 2.0, but its repository grants no licence to copy it (its
LICENSE file is GS1's IP-policy notice, no copyright licence), so the tests do not carry it. These
checks restate the requirements of the EPCIS 2.0 standard's text instead: its event types and
which fields each must have, eventTime with eventTimeZoneOffset, every identifier a URI, and its
JSON/JSON-LD binding (``@context``, ``type``, ``schemaVersion``, ``creationDate``,
``epcisBody.eventList``; readPoint and bizLocation as ``{"id": uri}``; a user extension field is a
compact IRI whose prefix ``@context`` declares).
"""

from __future__ import annotations

import re
from datetime import datetime
from urllib.parse import urlsplit

EPCIS_CONTEXT = "https://ref.gs1.org/standards/epcis/2.0.0/epcis-context.jsonld"
EVENT_TYPES = {
    "ObjectEvent",
    "AggregationEvent",
    "TransactionEvent",
    "TransformationEvent",
    "AssociationEvent",
}
#: The fields EPCIS 2.0 defines for an ObjectEvent (its own and those common to every event).
OBJECT_EVENT_FIELDS = {
    "type", "eventID", "eventTime", "recordTime", "eventTimeZoneOffset", "certificationInfo",
    "errorDeclaration", "epcList", "quantityList", "action", "bizStep", "disposition",
    "persistentDisposition", "readPoint", "bizLocation", "bizTransactionList", "sourceList",
    "destinationList", "sensorElementList", "ilmd",
}  # fmt: skip
_OFFSET = re.compile(r"[+-](0\d|1[0-3]):[0-5]\d|[+-]14:00")
#: CBV 2.0's business steps as the JSON binding writes them (bare words).
CBV_BIZ_STEPS = {
    "accepting", "arriving", "assembling", "collecting", "commissioning", "consigning",
    "creating_class_instance", "cycle_counting", "decommissioning", "departing", "destroying",
    "disassembling", "dispensing", "encoding", "entering_exiting", "holding", "inspecting",
    "installing", "killing", "loading", "other", "packing", "picking", "receiving", "removing",
    "repackaging", "repairing", "replacing", "reserving", "retail_selling", "sampling",
    "sensor_reporting", "shipping", "staging_outbound", "stock_taking", "stocking", "storing",
    "transporting", "unloading", "unpacking", "void_shipping",
}  # fmt: skip


def is_uri(value: object) -> bool:
    return isinstance(value, str) and bool(urlsplit(value).scheme) and " " not in value


def _time(value: object, where: str) -> None:
    assert isinstance(value, str), f"{where}: not a string"
    parsed = datetime.fromisoformat(value.replace("Z", "+00:00"))
    assert parsed.tzinfo is not None, f"{where}: {value} has no time zone"


def check_document(document: dict) -> None:
    """Raise AssertionError naming the first requirement the document breaks."""
    context = document["@context"]
    contexts = context if isinstance(context, list) else [context]
    assert EPCIS_CONTEXT in contexts, "@context: the EPCIS 2.0 context is missing"
    prefixes = {k: v for c in contexts if isinstance(c, dict) for k, v in c.items()}
    assert all(is_uri(v) for v in prefixes.values()), "@context: a prefix that is not a URI"
    assert document["type"] == "EPCISDocument"
    assert document["schemaVersion"] == "2.0"
    _time(document["creationDate"], "creationDate")
    events = document["epcisBody"]["eventList"]
    assert isinstance(events, list)
    for n, event in enumerate(events):
        check_event(event, prefixes, f"eventList[{n}]")


def check_event(event: dict, prefixes: dict, where: str) -> None:
    assert event["type"] in EVENT_TYPES, f"{where}.type"
    _time(event["eventTime"], f"{where}.eventTime")
    assert _OFFSET.fullmatch(event["eventTimeZoneOffset"]), f"{where}.eventTimeZoneOffset"
    if "eventID" in event:
        assert is_uri(event["eventID"]), f"{where}.eventID"
    if event["type"] == "ObjectEvent":
        assert event["action"] in {"OBSERVE", "ADD", "DELETE"}, f"{where}.action"
        assert "epcList" in event or "quantityList" in event, f"{where}: neither epcList nor quantityList"
        assert all(is_uri(epc) for epc in event.get("epcList", [])), f"{where}.epcList"
        assert "ilmd" not in event or event["action"] == "ADD", f"{where}: ilmd only with ADD"
        for key in event:
            if ":" in key:
                prefix = key.split(":", 1)[0]
                assert prefix in prefixes, f"{where}.{key}: prefix {prefix!r} not declared in @context"
            else:
                assert key in OBJECT_EVENT_FIELDS, f"{where}.{key}: not an ObjectEvent field"
    for place in ("readPoint", "bizLocation"):
        if place in event:
            assert is_uri(event[place]["id"]), f"{where}.{place}.id"
    if "bizStep" in event:
        step = event["bizStep"]
        assert step in CBV_BIZ_STEPS or is_uri(step), f"{where}.bizStep {step!r}: neither CBV nor a URI"
