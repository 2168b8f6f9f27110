"""The ``layout.json`` schema (formats.md section 3) and its validation.

Every problem is reported as ``<file>: <json path>: <what is wrong>``, e.g.
``layout.json: items[12].tags[0].epc: duplicate EPC E280... (also at items[3].tags[1].epc)``, so a
user can find the offending field in a file of thousands of items.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from shelfscan.epcs.gs1 import normalize_location
from shelfscan.errors import InputError

_HEX = re.compile(r"[0-9A-Fa-f]+")
#: Longest EPC the database stores (``epcs.epc`` is ``String(64)``).
MAX_EPC_CHARS = 64
#: Longest identifier (site, slot, item, SKU, aisle) the database stores.
MAX_ID_CHARS = 64


def normalize_epc(value: object) -> str:
    """An EPC upper-cased (formats.md: case-insensitive on input); ValueError if it is not hex."""
    if not isinstance(value, str):
        raise ValueError(f"EPC must be a string, not {type(value).__name__}")
    if not value or len(value) > MAX_EPC_CHARS or not _HEX.fullmatch(value):
        raise ValueError(f"{value!r} is not a hex EPC of 1 to {MAX_EPC_CHARS} characters")
    return value.upper()


Identifier = Annotated[str, Field(min_length=1, max_length=MAX_ID_CHARS)]


def _finite(values: list[float], what: str) -> list[float]:
    for value in values:
        if not math.isfinite(value):
            raise ValueError(f"{what} must be finite numbers, got {value}")
    return values


class _Model(BaseModel):
    # Readers ignore unknown fields (formats.md: writers may add fields).
    model_config = ConfigDict(extra="ignore", strict=False, frozen=True)


def _location(value: object) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str):
        raise ValueError(f"gln must be a string, not {type(value).__name__}")
    return normalize_location(value)


class SlotSpec(_Model):
    slot_id: Identifier
    aisle_id: Identifier | None = None
    min_m: tuple[float, float, float]
    max_m: tuple[float, float, float]
    #: The slot's GS1 location (a GLN, SGLN URI or GLN Digital Link), for EPCIS; optional.
    gln: str | None = None

    @field_validator("gln", mode="before")
    @classmethod
    def _gln(cls, value: object) -> str | None:
        return _location(value)

    @model_validator(mode="after")
    def _box(self) -> SlotSpec:
        _finite([*self.min_m, *self.max_m], "min_m and max_m")
        for axis, lo, hi in zip("xyz", self.min_m, self.max_m, strict=True):
            if lo > hi:
                raise ValueError(f"min_m {axis} {lo} is above max_m {axis} {hi}")
        return self


class TagSpec(_Model):
    epc: str
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis: tuple[float, float, float] | None = None
    array: Annotated[str, Field(min_length=1, max_length=32)] | None = None
    index: Annotated[int, Field(ge=0)] | None = None

    @field_validator("epc", mode="before")
    @classmethod
    def _epc(cls, value: object) -> str:
        return normalize_epc(value)

    @field_validator("offset_m")
    @classmethod
    def _offset(cls, value: tuple[float, float, float]) -> tuple[float, float, float]:
        _finite(list(value), "offset_m")
        return value

    @field_validator("axis")
    @classmethod
    def _axis(cls, value: tuple[float, float, float] | None) -> tuple[float, float, float] | None:
        if value is None:
            return None
        _finite(list(value), "axis")
        if math.hypot(*value) == 0.0:
            raise ValueError("axis must not be the zero vector")
        return value


class ItemSpec(_Model):
    item_id: Identifier
    sku: Identifier | None = None
    slot_id: Identifier | None = None
    dims_m: tuple[float, float, float] | None = None
    tags: list[TagSpec] = []

    @field_validator("dims_m")
    @classmethod
    def _dims(cls, value: tuple[float, float, float] | None) -> tuple[float, float, float] | None:
        if value is None:
            return None
        _finite(list(value), "dims_m")
        if min(value) <= 0:
            raise ValueError(f"dims_m must be positive, got {list(value)}")
        return value


class ReferenceTagSpec(_Model):
    epc: str
    position_m: tuple[float, float, float]

    @field_validator("epc", mode="before")
    @classmethod
    def _epc(cls, value: object) -> str:
        return normalize_epc(value)

    @field_validator("position_m")
    @classmethod
    def _position(cls, value: tuple[float, float, float]) -> tuple[float, float, float]:
        _finite(list(value), "position_m")
        return value


#: how far a surface normal's length may be from 1 and still be taken as a unit vector (normalised)
UNIT_TOLERANCE = 1e-3


class SurfaceSpec(_Model):
    """A reflecting plane (formats.md section 3, ``surfaces``); the normal points toward the aisle."""

    surface_id: Identifier
    kind: Literal["shelf_back", "floor", "wall", "ceiling", "other"]
    point_m: tuple[float, float, float]
    normal: tuple[float, float, float]
    min_m: tuple[float, float, float] | None = None
    max_m: tuple[float, float, float] | None = None
    reflection: Annotated[float, Field(ge=-1.0, le=1.0)] | None = None

    @field_validator("point_m", "min_m", "max_m")
    @classmethod
    def _finite_vector(cls, value: tuple[float, float, float] | None) -> tuple[float, float, float] | None:
        if value is not None:
            _finite(list(value), "coordinates")
        return value

    @field_validator("normal")
    @classmethod
    def _unit(cls, value: tuple[float, float, float]) -> tuple[float, float, float]:
        _finite(list(value), "normal")
        length = math.hypot(*value)
        if abs(length - 1.0) > UNIT_TOLERANCE:
            raise ValueError(f"must be a unit vector (its length is {length:.6g})")
        return (value[0] / length, value[1] / length, value[2] / length)

    @model_validator(mode="after")
    def _extent(self) -> SurfaceSpec:
        if self.min_m is not None and self.max_m is not None:
            for axis, lo, hi in zip("xyz", self.min_m, self.max_m, strict=True):
                if lo > hi:
                    raise ValueError(f"min_m {axis} {lo} is above max_m {axis} {hi}")
        return self


class LayoutSpec(_Model):
    site_id: Identifier
    #: The site's GS1 location, for EPCIS; optional.
    gln: str | None = None
    slots: list[SlotSpec] = []
    items: list[ItemSpec] = []
    reference_tags: list[ReferenceTagSpec] = []
    surfaces: list[SurfaceSpec] = []

    @field_validator("gln", mode="before")
    @classmethod
    def _gln(cls, value: object) -> str | None:
        return _location(value)


def json_path(loc: tuple[int | str, ...]) -> str:
    """``("items", 12, "tags", 0, "epc")`` -> ``items[12].tags[0].epc``."""
    path = ""
    for part in loc:
        if isinstance(part, int):
            path += f"[{part}]"
        else:
            path += f".{part}" if path else str(part)
    return path or "(top level)"


def first_error(exc: ValidationError) -> tuple[str, str]:
    """The first validation problem as (JSON path, message in words)."""
    error = exc.errors(include_url=False)[0]
    loc = tuple(error["loc"])
    message = str(error["msg"])
    if message.startswith("Value error, "):
        message = message[len("Value error, ") :]
    if error["type"] == "missing":
        message = "is required"
    elif "input" in error and error["type"] not in ("value_error",):
        message = f"{message} (got {json.dumps(error['input'], default=str)[:80]})"
    return json_path(loc), message


def json_object(source: Path | dict[str, Any], source_name: str) -> dict[str, Any]:
    """The JSON object in file ``source`` (or ``source`` itself, already decoded).

    Raises InputError naming ``source_name`` (and the line and column of a syntax error) for a file
    that cannot be read, is empty, is not UTF-8 or not JSON, or holds anything but an object.
    """
    if isinstance(source, Path):
        try:
            raw = source.read_bytes()
        except OSError as exc:
            raise InputError(f"{source_name}: cannot read: {exc.strerror or exc}") from exc
        if not raw.strip():
            raise InputError(f"{source_name}: file is empty")
        try:
            data = json.loads(raw)
        except UnicodeDecodeError as exc:
            raise InputError(f"{source_name}: not UTF-8 text at byte {exc.start}") from exc
        except json.JSONDecodeError as exc:
            raise InputError(
                f"{source_name} line {exc.lineno} column {exc.colno}: invalid JSON: {exc.msg}"
            ) from exc
    else:
        data = source
    if not isinstance(data, dict):
        raise InputError(f"{source_name}: (top level): expected a JSON object, got {type(data).__name__}")
    return data


def _cross_check(layout: LayoutSpec) -> list[tuple[str, str]]:
    """Uniqueness and references across the file: what one field cannot know alone."""
    problems: list[tuple[str, str]] = []
    slot_at: dict[str, str] = {}
    for i, slot in enumerate(layout.slots):
        here = f"slots[{i}].slot_id"
        if slot.slot_id in slot_at:
            problems.append((here, f"duplicate slot_id {slot.slot_id} (also at {slot_at[slot.slot_id]})"))
        slot_at.setdefault(slot.slot_id, here)
    item_at: dict[str, str] = {}
    epc_at: dict[str, str] = {}
    for i, item in enumerate(layout.items):
        here = f"items[{i}].item_id"
        if item.item_id in item_at:
            problems.append((here, f"duplicate item_id {item.item_id} (also at {item_at[item.item_id]})"))
        item_at.setdefault(item.item_id, here)
        if item.slot_id is not None and item.slot_id not in slot_at:
            problems.append((f"items[{i}].slot_id", f"unknown slot_id {item.slot_id} (not in slots)"))
        for j, tag in enumerate(item.tags):
            where = f"items[{i}].tags[{j}].epc"
            if tag.epc in epc_at:
                problems.append((where, f"duplicate EPC {tag.epc} (also at {epc_at[tag.epc]})"))
            epc_at.setdefault(tag.epc, where)
    for k, ref in enumerate(layout.reference_tags):
        where = f"reference_tags[{k}].epc"
        if ref.epc in epc_at:
            problems.append((where, f"duplicate EPC {ref.epc} (also at {epc_at[ref.epc]})"))
        epc_at.setdefault(ref.epc, where)
    surface_at: dict[str, str] = {}
    for k, surface in enumerate(layout.surfaces):
        here = f"surfaces[{k}].surface_id"
        if surface.surface_id in surface_at:
            problems.append(
                (
                    here,
                    f"duplicate surface_id {surface.surface_id} (also at {surface_at[surface.surface_id]})",
                )
            )
        surface_at.setdefault(surface.surface_id, here)
    return problems


def parse_layout(source: Path | dict[str, Any], *, source_name: str = "layout.json") -> LayoutSpec:
    """A validated layout from a file or an already decoded JSON object.

    Raises InputError ``<source_name>: <json path>: <problem>`` for the first problem found.
    """
    data = json_object(source, source_name)
    try:
        layout = LayoutSpec.model_validate(data)
    except ValidationError as exc:
        path, message = first_error(exc)
        raise InputError(f"{source_name}: {path}: {message}") from exc
    problems = _cross_check(layout)
    if problems:
        path, message = problems[0]
        more = f" (and {len(problems) - 1} more problem(s))" if len(problems) > 1 else ""
        raise InputError(f"{source_name}: {path}: {message}{more}")
    return layout
