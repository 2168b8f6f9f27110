"""Finding localization plugins: one entry-point group, built-ins registered like third-party ones.

In the spirit of flake8's plugin finder: ``importlib.metadata.entry_points(group=...)``, a small
record per loaded plugin, deterministic order, a plugin that fails to import reported (not fatal
to the others), and two plugins with one name a start-up error. Tests build a registry from
explicit classes instead of picking up whatever happens to be installed.
"""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from pydantic import BaseModel, ValidationError

from shelfscan.errors import InputError, NotFoundError, ShelfscanError
from shelfscan.localize.api import ENTRY_POINT_GROUP, AutoLocalizer, Localizer


class DuplicatePluginError(ShelfscanError):
    pass


@dataclass(frozen=True)
class LoadedPlugin:
    name: str
    version: str
    cls: type
    distribution: str | None = None
    entry_point: str | None = None

    @property
    def auto_order(self) -> int | None:
        """Where the plugin runs in ``auto`` (ascending), or None: it runs only when named."""
        return getattr(self.cls, "auto_order", None)

    @property
    def auto_reason(self) -> str | None:
        """The plugin's own words for what its ``accepts`` takes (optional ``auto_reason``)."""
        return getattr(self.cls, "auto_reason", None)

    @property
    def whole_pass(self) -> bool:
        """Whether the plugin needs all of a pass's tags at once (optional ``whole_pass``): it derives
        something from them together, so a run that includes it is not split into shards."""
        return bool(getattr(self.cls, "whole_pass", False))

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "version": self.version,
            "distribution": self.distribution,
            "auto_order": self.auto_order,
            "params_schema": self.cls.Params.model_json_schema(),
        }


def check_plugin_class(cls: object) -> None:
    """Raise TypeError unless ``cls`` has what the contract in ``localize.api`` asks for.

    The :class:`~shelfscan.localize.api.Localizer` protocol always; when the class declares
    ``auto_order``, the :class:`~shelfscan.localize.api.AutoLocalizer` protocol as well.
    """
    problems = []
    for attr in ("name", "version"):
        if not isinstance(getattr(cls, attr, None), str) or not getattr(cls, attr):
            problems.append(f"class attribute {attr!r} must be a non-empty string")
    params = getattr(cls, "Params", None)
    if not (isinstance(params, type) and issubclass(params, BaseModel)):
        problems.append("class attribute 'Params' must be a pydantic model")
    if not callable(getattr(cls, "localize", None)):
        problems.append("method 'localize(data, params, progress=None)' is missing")
    if not problems and not isinstance(cls, Localizer):
        problems.append("it does not implement the Localizer protocol of shelfscan.localize.api")
    if hasattr(cls, "auto_order"):
        order = cls.auto_order  # type: ignore[attr-defined]
        if isinstance(order, bool) or not isinstance(order, int):
            problems.append(f"class attribute 'auto_order' must be an int, not {order!r}")
        if not callable(getattr(cls, "accepts", None)):
            problems.append("it declares 'auto_order' but no method 'accepts(data) -> frozenset[str]'")
        elif not problems and not isinstance(cls, AutoLocalizer):
            problems.append("it declares 'auto_order' but does not implement the AutoLocalizer protocol")
    reason = getattr(cls, "auto_reason", None)
    if reason is not None and not (isinstance(reason, str) and reason):
        problems.append("class attribute 'auto_reason', where given, must be a non-empty string")
    if problems:
        raise TypeError("; ".join(problems))


@dataclass
class PluginRegistry:
    plugins: dict[str, LoadedPlugin] = field(default_factory=dict)
    #: entry point -> why it could not be loaded
    errors: dict[str, str] = field(default_factory=dict)

    @classmethod
    def from_classes(cls, classes: Iterable[type]) -> PluginRegistry:
        registry = cls()
        for plugin_cls in classes:
            registry.add(plugin_cls)
        return registry

    @classmethod
    def from_entry_points(cls, eps: Iterable[EntryPoint] | None = None) -> PluginRegistry:
        registry = cls()
        found = sorted(
            entry_points(group=ENTRY_POINT_GROUP) if eps is None else eps, key=lambda e: (e.name, e.value)
        )
        for ep in found:
            label = f"{ep.name} = {ep.value}"
            try:
                plugin_cls = ep.load()
                check_plugin_class(plugin_cls)
            except Exception as exc:  # a broken plugin is reported, not fatal to the others
                registry.errors[label] = f"{type(exc).__name__}: {exc}"
                continue
            if plugin_cls.name != ep.name:
                registry.errors[label] = (
                    f"entry point name {ep.name!r} differs from the plugin's name {plugin_cls.name!r}"
                )
                continue
            dist = ep.dist.name if ep.dist is not None else None
            registry.add(plugin_cls, distribution=dist, entry_point=ep.value)
        return registry

    def add(
        self, plugin_cls: type, *, distribution: str | None = None, entry_point: str | None = None
    ) -> LoadedPlugin:
        check_plugin_class(plugin_cls)
        name = plugin_cls.name  # type: ignore[attr-defined]
        if name in self.plugins:
            other = self.plugins[name]
            raise DuplicatePluginError(
                f"two localization plugins are named {name!r}: {other.entry_point or other.cls.__module__} "
                f"({other.distribution}) and {entry_point or plugin_cls.__module__} ({distribution}); uninstall one"
            )
        loaded = LoadedPlugin(name, plugin_cls.version, plugin_cls, distribution, entry_point)  # type: ignore[attr-defined]
        self.plugins[name] = loaded
        return loaded

    def get(self, name: str) -> LoadedPlugin:
        if name not in self.plugins:
            known = ", ".join(sorted(self.plugins)) or "none"
            raise NotFoundError(f"no localization plugin named {name!r} (installed: {known})")
        return self.plugins[name]

    def names(self) -> list[str]:
        return sorted(self.plugins)

    def auto_chain(self, order: Sequence[str] = ()) -> list[LoadedPlugin]:
        """The plugins ``auto`` runs, in turn: by declared ``auto_order`` (then name), or as ``order`` names them.

        ``order`` (the ``SHELFSCAN_AUTO_ORDER`` setting) lists plugin names; only those run, in
        that order. Each must be installed and declare ``auto_order``.
        """
        if not order:
            auto = [p for p in self.plugins.values() if p.auto_order is not None]
            return sorted(auto, key=lambda p: (p.auto_order, p.name))
        chain = []
        for name in order:
            if name not in self.plugins:
                known = ", ".join(self.names()) or "none"
                raise NotFoundError(
                    f"SHELFSCAN_AUTO_ORDER names plugin {name!r}, which is not installed (installed: {known})"
                )
            plugin = self.plugins[name]
            if plugin.auto_order is None:
                raise InputError(
                    f"SHELFSCAN_AUTO_ORDER names plugin {name!r}, which does not take part in auto "
                    "(it declares no auto_order/accepts); run it by name instead"
                )
            if plugin not in chain:
                chain.append(plugin)
        return chain

    def describe(self) -> list[dict[str, Any]]:
        return [self.plugins[n].describe() for n in self.names()]

    def report_errors(self) -> None:
        for label, why in self.errors.items():
            print(f"shelfscan: warning: localization plugin {label} failed to load: {why}", file=sys.stderr)


@lru_cache(maxsize=1)
def installed() -> PluginRegistry:
    """The plugins installed in this environment, found once per process."""
    return PluginRegistry.from_entry_points()


def describe_plugins() -> list[dict[str, Any]]:
    return installed().describe()


def validate_params(plugin: LoadedPlugin, raw: Mapping[str, Any]) -> BaseModel:
    """The plugin's ``Params`` from user input, with errors that name the parameter."""
    fields = plugin.cls.Params.model_fields
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        known = ", ".join(sorted(fields)) or "none"
        raise InputError(f"plugin {plugin.name} has no parameter {unknown[0]!r} (parameters: {known})")
    try:
        return plugin.cls.Params.model_validate(dict(raw))
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "params"
        raise InputError(f"plugin {plugin.name} parameter {where}: {first['msg']}") from exc


def params_hash(params: BaseModel) -> str:
    """SHA-256 of the validated parameters in canonical JSON: what a stored result was made with."""
    canonical = json.dumps(params.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()
