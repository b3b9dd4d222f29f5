"""Names -> factories for laws and plant models: the in-tree scan merged with other packages' entry points.

- In this package: every factory decorated in the kind's folder (`pam_interfaces.registry_scan`,
  read without importing). A new module there is found at once, in an editable install too.
- In another package: an entry point in the kind's group (`pam_rigs.control_laws`,
  `pam_rigs.plant_models`) naming the factory, `<name> = <module>:<factory>`. Entry points into
  the scanned package are this package's own (setup.py writes them from the same scan) and give
  way to the scan, which is never out of date.
- The same name from two sources is a `RegistryError`, one line naming both.
Nothing is imported until a factory is loaded by name (`Registry.load`); an entry point's
summary is read from its decorator in the source too, or from the factory's docstring.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path
from typing import Any, TypeVar

from pam_interfaces.config import ConfigError
from pam_interfaces.registry_scan import NAME_PATTERN, Found, Kind, ScanError, scan_file, scan_folder

F = TypeVar("F", bound=Callable[..., Any])

# attributes the decorators set on a factory: what it was registered as
NAME_ATTR = "registry_name"
SUMMARY_ATTR = "registry_summary"


class RegistryError(ConfigError):
    """A name given by two sources, a malformed decorator or entry point: one line naming the culprits.
    A ConfigError, so every tool that reports bad configuration in one line reports this too."""

    def __init__(self, message: str) -> None:
        ValueError.__init__(self, message)
        self.key = ""
        self.problem = message


def mark(name: str, summary: str) -> Callable[[F], F]:
    """The decorator body of `control_law` and `plant_model`: the factory, unchanged, with its
    registered name and summary as attributes (the scan reads the same from the source)."""

    def decorate(factory: F) -> F:
        setattr(factory, NAME_ATTR, name)
        setattr(factory, SUMMARY_ATTR, summary)
        return factory

    return decorate


@dataclass(frozen=True)
class Registered:
    """One name in a registry and where its factory is."""

    name: str
    target: str  # `module:attr`
    source: str  # for messages and listings: a file and line, or an entry point and its distribution
    summary: str | None  # None: an entry point's, read when listed (`Registry.summary`)
    entry_point: EntryPoint | None = None

    @property
    def module(self) -> str:
        return self.target.partition(":")[0]

    @property
    def distribution(self) -> str:
        """`<name> <version>` of the distribution whose entry point this is ('' if scanned)."""
        return distribution_of(self.entry_point) if self.entry_point is not None else ""


def distribution_of(entry_point: EntryPoint) -> str:
    dist = entry_point.dist
    return f"{dist.name} {dist.version}" if dist is not None else ""


def from_scan(found: Found) -> Registered:
    return Registered(found.name, found.target, found.where, found.summary)


def from_entry_point(entry_point: EntryPoint, what: str) -> Registered:
    """An entry point as a registry entry; a name that cannot be a law or model name is refused."""
    dist = distribution_of(entry_point)
    source = f"entry point {entry_point.name} = {entry_point.value}" + (f" of {dist}" if dist else "")
    if not NAME_PATTERN.match(entry_point.name):
        raise RegistryError(f"{what} name {entry_point.name!r} must be lower case letters, digits and _ ({source})")
    return Registered(entry_point.name, entry_point.value, source, None, entry_point)


class Registry:
    """The laws or the plant models, by name (see the module docstring)."""

    def __init__(self, kind: Kind, folder: Path | None = None) -> None:
        self.kind = kind
        self.folder = folder or kind.folder()
        self._entries: dict[str, Registered] | None = None
        self._loaded: dict[str, Any] = {}

    def entries(self) -> dict[str, Registered]:
        """Name -> entry, sorted by name; scanned once per process (the installed distributions' metadata
        costs 40-300 ms)."""
        if self._entries is None:
            try:
                scanned = [from_scan(f) for f in scan_folder(self.folder, self.kind.package, self.kind.decorator)]
            except ScanError as err:
                raise RegistryError(str(err)) from None
            self._entries = dict(sorted(merge(scanned, self._external(), self.kind.what).items()))
        return self._entries

    def _external(self) -> list[Registered]:
        """The group's entry points, but those into the scanned package (this package's own)."""
        package = self.kind.package
        points = entry_points(group=self.kind.group)
        external = [ep for ep in points if not (ep.module == package or ep.module.startswith(f"{package}."))]
        return [from_entry_point(ep, self.kind.what) for ep in external]

    def names(self) -> list[str]:
        return list(self.entries())

    def load(self, name: str) -> Any:
        """The factory registered as `name`, its module imported once (KeyError if no such name; a module
        that cannot be imported, or raises at import, or lacks the factory: one line naming the entry)."""
        if name not in self._loaded:
            entry = self.entries()[name]
            module, _, attr = entry.target.partition(":")
            try:
                factory: Any = importlib.import_module(module)
            except ImportError as err:  # a package missing (another package's law, or what a law needs)
                raise RegistryError(f"{self.kind.what} {name!r} ({entry.source}) cannot be imported: {err}") from err
            except Exception as err:  # the module itself broken: a SyntaxError, or raising at import
                raise RegistryError(
                    f"{self.kind.what} {name!r} ({entry.source}) cannot be imported: {type(err).__name__}: {err}"
                ) from err
            try:
                for part in attr.split("."):
                    factory = getattr(factory, part)
            except AttributeError as err:
                raise RegistryError(f"{self.kind.what} {name!r} ({entry.source}) has no factory: {err}") from err
            marked = getattr(factory, NAME_ATTR, name)
            if marked != name:
                raise RegistryError(f"{self.kind.what} {name!r} ({entry.source}) is decorated as {marked!r}")
            self._loaded[name] = factory
        return self._loaded[name]

    def summary(self, name: str) -> str:
        """One line saying what `name` is: its decorator's summary (read from the source), else the
        factory's docstring's first line (the factory loaded)."""
        entry = self.entries()[name]
        if entry.summary is not None:
            return entry.summary
        try:
            decorated = self._decorated_summary(entry)
        except RegistryError:  # decorated under another name: refused, as when it is loaded
            raise
        except Exception as err:  # a parent package missing or broken (raising at import), a module unreadable
            return unreadable(err)
        if decorated is not None:
            return decorated
        try:
            factory = self.load(name)
        except RegistryError as err:
            return unreadable(err.__cause__ or err)
        return (inspect.getdoc(factory) or "").strip().split("\n")[0]

    def _decorated_summary(self, entry: Registered) -> str | None:
        """The summary of an entry point's factory from its decorator in the module's source (finding the
        module imports its parent packages only); None if it has no decorator there."""
        spec = importlib.util.find_spec(entry.module)
        if spec is None or not spec.origin or not spec.origin.endswith(".py"):
            return None
        attr = entry.target.partition(":")[2]
        for found in scan_file(Path(spec.origin), entry.module, self.kind.decorator):
            if found.attr == attr:
                if found.name != entry.name:
                    raise RegistryError(
                        f"{self.kind.what} {entry.name!r} ({entry.source}) is decorated as {found.name!r}"
                    )
                return found.summary
        return None

    def listing(self) -> dict[str, str]:
        """Name -> summary of every entry, sorted by name."""
        return {name: self.summary(name) for name in self.entries()}


def unreadable(err: BaseException) -> str:
    """The summary of an entry point whose source or module cannot be read: why, so that a listing
    still shows every other entry."""
    return f"(cannot be read: {type(err).__name__}: {err})"


def merge(scanned: list[Registered], external: list[Registered], what: str) -> dict[str, Registered]:
    """One entry per name; the same name from two sources is refused (the same target from two
    distributions, e.g. a package on the path twice, is one entry)."""
    merged: dict[str, Registered] = {}
    for entry in [*scanned, *external]:
        known = merged.get(entry.name)
        if known is None:
            merged[entry.name] = entry
        elif known.target != entry.target:
            raise RegistryError(f"{what} {entry.name!r} is given twice: {known.source} and {entry.source}")
    return merged
