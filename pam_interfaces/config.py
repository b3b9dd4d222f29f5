"""Typed, validated configuration from nested mappings (YAML or flattened ROS parameters).

A schema is a frozen dataclass whose fields carry a unit/doc string and optional bounds.
`load_section` walks a nested mapping against such a schema and raises one `ConfigError`
naming the dotted key that is missing, mistyped, out of range or unknown.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import stat
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration value is missing, mistyped, out of range or unknown; names the key."""

    def __init__(self, key: str, problem: str) -> None:
        super().__init__(f"config key '{key}': {problem}")
        self.key = key
        self.problem = problem


def param(
    doc: str,
    *,
    default: Any = dataclasses.MISSING,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    choices: tuple[str, ...] | None = None,
) -> Any:
    """Declare a schema field with its documentation (unit first) and its admissible range."""
    meta = {"doc": doc, "ge": ge, "gt": gt, "le": le, "lt": lt, "choices": choices}
    if isinstance(default, (list, dict)):
        frozen = tuple(default) if isinstance(default, list) else dict(default)
        return dataclasses.field(default_factory=lambda: frozen, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _check_number(key: str, value: Any, want_int: bool) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(key, f"expected a number, got {type(value).__name__} {value!r}")
    if want_int:
        if isinstance(value, float) and not value.is_integer():
            raise ConfigError(key, f"expected an integer, got {value!r}")
        return int(value)
    if not math.isfinite(float(value)):
        raise ConfigError(key, f"must be finite, got {value!r}")
    return float(value)


def _check_bounds(key: str, value: float, meta: Mapping[str, Any]) -> None:
    if meta.get("ge") is not None and not value >= meta["ge"]:
        raise ConfigError(key, f"must be >= {meta['ge']}, got {value!r}")
    if meta.get("gt") is not None and not value > meta["gt"]:
        raise ConfigError(key, f"must be > {meta['gt']}, got {value!r}")
    if meta.get("le") is not None and not value <= meta["le"]:
        raise ConfigError(key, f"must be <= {meta['le']}, got {value!r}")
    if meta.get("lt") is not None and not value < meta["lt"]:
        raise ConfigError(key, f"must be < {meta['lt']}, got {value!r}")


def _coerce(key: str, value: Any, hint: Any, meta: Mapping[str, Any]) -> Any:
    """`value` checked against the field type `hint` (and the field's bounds and choices); containers recurse."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None:
            return None
        return _coerce(key, value, options[0], meta)
    if dataclasses.is_dataclass(hint):
        return load_section(typing.cast(type, hint), value, key)  # a field's hint is a class, not an instance
    if origin is tuple:
        return _coerce_tuple(key, value, hint, meta)
    if origin is dict or hint is dict:
        return _coerce_dict(key, value, hint, meta)
    return _coerce_scalar(key, value, hint, meta)


def _coerce_tuple(key: str, value: Any, hint: Any, meta: Mapping[str, Any]) -> tuple[Any, ...]:
    (item_hint, *_rest) = typing.get_args(hint)
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
        raise ConfigError(key, f"expected a list, got {type(value).__name__} {value!r}")
    return tuple(_coerce(f"{key}[{i}]", v, item_hint, meta) for i, v in enumerate(value))


def _coerce_dict(key: str, value: Any, hint: Any, meta: Mapping[str, Any]) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(key, f"expected a mapping, got {type(value).__name__}")
    args = typing.get_args(hint)
    item_hint = args[1] if args else Any
    return {str(k): _coerce(f"{key}.{k}", v, item_hint, meta) for k, v in value.items()}


def _coerce_scalar(key: str, value: Any, hint: Any, meta: Mapping[str, Any]) -> Any:
    if hint is Any:
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, f"expected true or false, got {value!r}")
        return value
    if hint in (int, float):
        number = _check_number(key, value, hint is int)
        _check_bounds(key, number, meta)
        return number
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(key, f"expected a string, got {type(value).__name__} {value!r}")
        if meta.get("choices") and value not in meta["choices"]:
            raise ConfigError(key, f"must be one of {', '.join(meta['choices'])}; got {value!r}")
        return value
    raise TypeError(f"schema type {hint!r} of {key} is not supported")


def load_section(schema: type[T], data: Any, prefix: str) -> T:
    """Validate `data` (a mapping) against the dataclass `schema`; `prefix` names it in errors."""
    if not isinstance(data, Mapping):
        raise ConfigError(prefix, f"expected a mapping, got {type(data).__name__} {data!r}")
    hints = typing.get_type_hints(schema)
    fields = {f.name: f for f in dataclasses.fields(schema)}  # type: ignore[arg-type]  # schema: a dataclass
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{prefix}.{unknown[0]}", f"unknown key (known: {', '.join(fields)})")
    values: dict[str, Any] = {}
    for name, field in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name not in data:
            no_default = field.default is dataclasses.MISSING
            if no_default and field.default_factory is dataclasses.MISSING:
                raise ConfigError(key, "required key is missing")
            continue
        values[name] = _coerce(key, data[name], hints[name], field.metadata)
    instance = schema(**values)
    check = getattr(instance, "validate", None)
    if check is not None:
        check(prefix)
    return instance


def flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mapping -> dotted names, as ROS 2 parameters are named."""
    flat: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            flat.update(flatten(value, name))
        else:
            flat[name] = value
    return flat


def unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted ROS 2 parameter names -> nested mapping."""
    nested: dict[str, Any] = {}
    for name, value in flat.items():
        node = nested
        *parents, leaf = name.split(".")
        for part in parents:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(name, "is both a value and a section")
        node[leaf] = value
    return nested


# A rig file is a few kB of text (the largest shipped one is under 20 kB). 1 MiB is far above
# any rig and small enough that a wrong path (a log, an image, /dev/zero) fails at once.
MAX_PARAMETER_FILE_BYTES = 1 << 20


def read_parameter_text(path: str | Path, what: str = "rig file") -> str:
    """The text of a small UTF-8 parameter file, or one ConfigError naming the problem.

    Bounded work whatever the path is: only regular files are read (no /dev/zero, FIFO or
    directory), at most MAX_PARAMETER_FILE_BYTES + 1 bytes, and the bytes must be UTF-8 text
    without NUL (a binary or UTF-16 file is refused, not decoded into garbage).
    """
    path = Path(path)
    try:
        # O_NONBLOCK: opening a FIFO for reading would otherwise wait for a writer forever
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
        with os.fdopen(fd, "rb") as handle:
            if not stat.S_ISREG(os.fstat(handle.fileno()).st_mode):
                raise ConfigError(str(path), f"{what} is not a regular file")
            data = handle.read(MAX_PARAMETER_FILE_BYTES + 1)
    except OSError as err:
        raise ConfigError(str(path), f"cannot read {what}: {err.strerror}") from None
    if len(data) > MAX_PARAMETER_FILE_BYTES:
        raise ConfigError(str(path), f"{what} is larger than {MAX_PARAMETER_FILE_BYTES} bytes; not a rig file")
    if b"\0" in data:
        raise ConfigError(str(path), f"{what} holds NUL bytes (binary or UTF-16); expected UTF-8 text")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(str(path), f"{what} is not UTF-8 text (byte {err.start})") from None


class RosScalarLoader(yaml.SafeLoader):
    """SafeLoader that types plain scalars as ROS 2's parameter-file parser does, and refuses aliases.

    rcl_yaml_param_parser refuses `*alias` ("Will not support aliasing"): refused here too,
    before anything starts (it also rules out alias-expansion bombs).

    PyYAML follows YAML 1.1: `600_000.0` is a float and `1:30` the integer 90 (base 60), but
    rcl_yaml_param_parser (what `--params-file` uses in every node) reads a plain scalar as a
    number only if strtoll/strtod take all of it, so for the nodes both are strings and a node
    would die after start-up. Here they stay strings too, so the schema refuses them before
    anything starts ("expected a number, got str '600_000.0'"). `3.0e6` and `1e-5` are floats,
    as in YAML 1.2 and ROS 2.
    """

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, f"alias *{event.anchor}: ROS 2 parameter files cannot use YAML aliases", event.start_mark
            )
        return super().compose_node(parent, index)

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        """A key given twice in one mapping is refused: PyYAML keeps the last value, the nodes'
        rcl_yaml_param_parser the first, so the value checked here would not be the value run."""
        seen: set[str] = set()
        for key_node, _ in node.value if isinstance(node, yaml.MappingNode) else ():
            if isinstance(key_node, yaml.ScalarNode):
                if key_node.value in seen:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"key {key_node.value!r} is given twice in one mapping", key_node.start_mark
                    )
                seen.add(key_node.value)
        return super().construct_mapping(node, deep)


def _ros_number(kind: str) -> Any:
    base = getattr(yaml.SafeLoader, f"construct_yaml_{kind}")

    def construct(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> Any:
        if isinstance(node.value, str) and ("_" in node.value or ":" in node.value):
            return node.value  # not a number for ROS 2: leave it to the schema to refuse
        return base(loader, node)

    return construct


RosScalarLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)
RosScalarLoader.add_constructor("tag:yaml.org,2002:int", _ros_number("int"))
RosScalarLoader.add_constructor("tag:yaml.org,2002:float", _ros_number("float"))


def load_yaml_text(text: str, where: str) -> Any:
    """YAML text with ROS 2's number rules (RosScalarLoader); a syntax error is one ConfigError."""
    try:
        return yaml.load(text, Loader=RosScalarLoader)
    except yaml.YAMLError as err:
        raise ConfigError(where, f"is not valid YAML: {' '.join(str(err).split())}") from None
    except RecursionError:  # PyYAML composes nested collections recursively
        raise ConfigError(where, "is nested too deeply (hundreds of levels); not a parameter file") from None


def _primitive_kind(value: Any) -> str | None:
    """The ROS 2 parameter type of a scalar (bool before int: True is an int in Python)."""
    for kind, types_ in (("bool", bool), ("integer", int), ("double", float), ("string", str)):
        if isinstance(value, types_):
            return kind
    return None


def check_ros_parameters(parameters: Any, where: str = "") -> None:
    """ConfigError naming the first value a node's ROS 2 parameter parser would refuse or mistype.

    PyYAML takes more than rcl_yaml_param_parser does; without this a node died after start-up
    (half-written run directory). Leaves must be bool, integer, double or string, or a non-empty
    array of ONE of those types ([1, 2.5] is refused by rcl: write [1.0, 2.5]); no empty section,
    no null (ROS 2 reads it as the string 'null'), no nested arrays or arrays of mappings.
    """
    if isinstance(parameters, Mapping):
        if not parameters and where:
            raise ConfigError(where, "is an empty section; ROS 2 cannot declare it (remove it)")
        for key, value in parameters.items():
            if not isinstance(key, str) or not key:
                raise ConfigError(f"{where}.{key}" if where else str(key), "parameter names must be non-empty text")
            check_ros_parameters(value, f"{where}.{key}" if where else key)
        return
    if isinstance(parameters, list):
        if not parameters:
            raise ConfigError(where, "is an empty array; ROS 2 cannot type it (give at least one value)")
        kinds = [_primitive_kind(item) for item in parameters]
        if None in kinds:
            raise ConfigError(where, "arrays hold only numbers, booleans or strings (no null, arrays or mappings)")
        if len(set(kinds)) > 1:
            named = typing.cast("list[str]", kinds)  # no None left (raised above)
            raise ConfigError(
                where,
                f"mixes {' and '.join(sorted(set(named)))} values; ROS 2 arrays hold one "
                "type (write 1.0, not 1, in an array of doubles)",
            )
        return
    if _primitive_kind(parameters) is None:
        what = "null (empty)" if parameters is None else type(parameters).__name__
        raise ConfigError(where, f"is {what}; a ROS 2 parameter is a number, boolean, string or array of one type")


# The run-level parameter `executor` (how a process spins its nodes, pam_ros/runner.py); the first is
# the default. Here, not in the runner, so that pam-run refuses a bad $PAM_EXECUTOR without rclpy.
# `split`, not `events`: rclpy's EventsExecutor queues one event per message it has not served yet,
# without bound (a 10 kHz stray flood: about +1.2 MB/s; bench/stray_flood.py, test_runner_executor.py).
EXECUTORS = ("split", "events", "single_threaded")
EXECUTOR_ENV = "PAM_EXECUTOR"  # the default of `executor` when no parameter sets it (pam-run passes its environment)


def check_executor(kind: str, source: str) -> str:
    """`kind` if it is one of EXECUTORS (exactly: no case folding, no blanks), else a ConfigError naming `source`."""
    if kind not in EXECUTORS:
        raise ConfigError(source, f"{kind!r} is not one of {', '.join(EXECUTORS)}")
    return kind
