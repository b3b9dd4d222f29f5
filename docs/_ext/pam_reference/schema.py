"""The rig-file and campaign-file reference, from the schema dataclasses themselves.

Every section of a rig file is a frozen dataclass of `pam_interfaces.config.param(...)` fields (unit
first in the doc, bounds, choices): `load_section` validates against them, and this module renders
them, so the page says what the loader checks. A law's block schema is the dataclass its law's
constructor takes (the law factory's return annotation), a model's the dataclass its model's
constructor takes: a new law or model appears here with no edit.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from pam_reference.markdown import code, doc_text, page, table


@dataclass(frozen=True)
class FieldRow:
    """One key of a schema as the reference shows it."""

    key: str
    kind: str
    default: str
    bounds: str
    doc: str


def is_schema(hint: Any) -> bool:
    """True for a config dataclass: a dataclass whose fields carry `param(...)` metadata."""
    if not (isinstance(hint, type) and dataclasses.is_dataclass(hint)):
        return False
    return any("doc" in f.metadata for f in dataclasses.fields(hint))


def _optional(hint: Any) -> tuple[Any, bool]:
    """(the hint without `| None`, whether it had it)."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(hint) if a is not type(None)]
        return options[0], len(options) < len(typing.get_args(hint))
    return hint, False


def type_name(hint: Any) -> str:
    """A hint as a YAML reader thinks of it: number, integer, list of number, mapping, ..."""
    hint, optional = _optional(hint)
    names = {float: "number", int: "integer", str: "string", bool: "boolean"}
    origin = typing.get_origin(hint)
    if hint in names:
        text = names[hint]
    elif origin is tuple:
        text = f"list of {type_name(typing.get_args(hint)[0])}"
    elif origin is dict or hint is dict:
        args = typing.get_args(hint)
        value = args[1] if args else Any
        text = "mapping" if value is Any else f"mapping of name to {type_name(value)}"
    elif is_schema(hint):
        text = "section"
    else:
        text = "any"
    return f"{text} (optional)" if optional else text


def default_text(field: dataclasses.Field[Any]) -> str:
    """`required`, or the default as YAML would write it."""
    if field.default is not dataclasses.MISSING:
        value = field.default
    elif field.default_factory is not dataclasses.MISSING:
        value = field.default_factory()
    else:
        return "required"
    if dataclasses.is_dataclass(value):
        return "(its defaults)"
    if isinstance(value, tuple):
        value = list(value)
    if value is None:
        return "unset"
    if isinstance(value, bool):
        return code("true" if value else "false")
    if isinstance(value, str):
        return code(value or "''")
    return code(str(value))


def bounds_text(meta: Mapping[str, Any]) -> str:
    """The admissible range or choices of a field, as `load_section` checks them."""
    parts = [
        f"{symbol} {meta[name]:g}"
        for name, symbol in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<"))
        if meta.get(name) is not None
    ]
    if meta.get("choices"):
        parts.append("one of " + ", ".join(code(choice if choice != "" else "''") for choice in meta["choices"]))
    return ", ".join(parts)


def schema_rows(schema: type, prefix: str = "") -> list[FieldRow]:
    """Every key of `schema`, nested sections expanded (`a.b.c`; a mapping of sections as `a.<name>.c`)."""
    hints = typing.get_type_hints(schema)
    rows: list[FieldRow] = []
    for field in dataclasses.fields(schema):
        key = f"{prefix}.{field.name}" if prefix else field.name
        hint, _ = _optional(hints[field.name])
        meta = field.metadata
        rows.append(FieldRow(key, type_name(hints[field.name]), default_text(field), bounds_text(meta), meta["doc"]))
        if is_schema(hint):
            rows += schema_rows(hint, key)
        elif typing.get_origin(hint) is dict and is_schema(typing.get_args(hint)[1]):
            rows += schema_rows(typing.get_args(hint)[1], f"{key}.<name>")
    return rows


def schema_table(schema: type, prefix: str = "") -> list[str]:
    """The table of `schema`'s keys."""
    rows = [(code(r.key), r.kind, r.default, r.bounds, doc_text(r.doc)) for r in schema_rows(schema, prefix)]
    return table(("key", "type", "default", "bounds", "meaning (unit first)"), rows)


def qualified(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def constructed_schema(factory: Callable[..., Any]) -> type:
    """The schema dataclass that the object `factory` returns takes in its constructor.

    A law factory returns its law, whose `__init__` takes the block's config dataclass; a model
    factory returns its model, whose `__init__` takes the `plant.params` dataclass."""
    made = typing.get_type_hints(factory).get("return")
    if not isinstance(made, type):
        raise LookupError(f"{factory.__module__}.{factory.__qualname__}: no return annotation naming a class")
    init = next(vars(cls)["__init__"] for cls in made.__mro__ if "__init__" in vars(cls))
    for hint in typing.get_type_hints(init).values():
        if is_schema(hint):
            return typing.cast(type, hint)
    raise LookupError(f"{qualified(made)}.__init__ takes no config dataclass")


def laws() -> dict[str, type]:
    """Law name (registry) -> its block's schema."""
    from pam_control.laws import law_summaries, load_law

    return {name: constructed_schema(load_law(name)) for name in sorted(law_summaries())}


def models() -> dict[str, type]:
    """Model name (registry) -> its `plant.params` schema."""
    from pam_sim.models import load_model, model_summaries

    return {name: constructed_schema(load_model(name)) for name in sorted(model_summaries())}


def scenario_kinds() -> dict[str, type]:
    from pam_control.reference import SCENARIO_KINDS

    return dict(SCENARIO_KINDS)


def _section(title: str, schema: type, prefix: str, note: str = "") -> Iterator[str]:
    yield f"{title}"
    yield ""
    yield f"Schema {code(qualified(schema))}." + (f" {note}" if note else "")
    first = (schema.__doc__ or "").strip().split("\n\n")[0]
    if first:
        yield ""
        yield doc_text(first)
    yield ""
    yield from schema_table(schema, prefix)
    yield ""


def parameters_page() -> str:
    """reference/parameters.md: every key a rig file may hold."""
    from pam_hw.channels import DaqConfig
    from pam_interfaces.rig import RigConfig
    from pam_sim.plant import PlantCommon

    body: list[str] = []
    body += _section("## `rig`", RigConfig, "rig")
    body += _section("## `plant`", PlantCommon, "plant", "`plant.params` is the model's own schema, below.")
    for name, schema in models().items():
        body += _section(f"### `plant.params` of model `{name}`", schema, "plant.params")
    body += [
        "## `controllers.<name>`",
        "",
        "A block is named after its law: `<law>` or `<law>_<variant>`. Its `law:` key picks the schema.",
        "",
    ]
    for name, schema in laws().items():
        body += _section(f"### law `{name}`", schema, f"controllers.{name}")
    body += ["## `scenarios.<name>`", "", "Its `kind:` key picks the schema.", ""]
    for name, schema in scenario_kinds().items():
        body += _section(f"### kind `{name}`", schema, f"scenarios.{name}")
    body += _section("## `daq`", DaqConfig, "daq", "Read by `plant_daq` only; optional elsewhere.")
    intro = (
        "A rig file is a ROS 2 parameter file (`/**: ros__parameters:`). Every node validates the "
        "sections it reads at start-up against these schemas: a key that is missing (where no default is "
        "given), unknown, of the wrong type or outside its bounds is refused in one line naming it, before "
        "anything starts. Units are SI (Pa gauge, m, rad, N, s); the meaning column gives the unit first. "
        "Relations between keys (a range not inverted, one entry per channel, a braid angle below the "
        "neutral angle) are checked too: see [the refusals](refusals.md). `pam-run --set key=value` "
        "overrides any of them for one run."
    )
    return page("Rig file parameters", intro, body)


def campaign_page() -> str:
    """reference/campaign_file.md: every key of a campaign file."""
    from pam_tools.campaign.schema import CampaignConfig

    intro = (
        "A campaign file holds one `campaign:` mapping, validated like a rig file: a bad key is one line "
        "naming it, exit 2, before any run. See `pam-campaign` in [the command-line reference](cli.md)."
    )
    return page("Campaign file", intro, list(_section("## `campaign`", CampaignConfig, "campaign")))
