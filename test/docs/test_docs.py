"""The docs site: it builds with warnings as errors (broken cross-references and heading anchors
included), its reference pages hold what the code holds, and the README's links lead somewhere."""

from __future__ import annotations

import re
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
sys.path.insert(0, str(DOCS / "_ext"))

from pam_reference import cli, generated, graph, refusals, schema, write_reference  # noqa: E402  (docs/_ext on the path)

LINK = re.compile(r"\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


def local_links(page: Path) -> list[str]:
    """The targets of `page`'s Markdown links that point into the repository (no URL, no bare anchor)."""
    targets = LINK.findall(page.read_text(encoding="utf-8"))
    return [t for t in targets if not re.match(r"[a-z][a-z0-9+.-]*:", t) and not t.startswith("#")]


GENERATED = {path.resolve() for path in generated(DOCS)}


def missing_targets(page: Path) -> list[str]:
    """Links of `page` to no file (anchors are Sphinx's to check); generated pages count as there (every
    docs build writes them, see docs/_ext/pam_reference)."""
    missing = []
    for target in local_links(page):
        path = (page.parent / target.split("#")[0]).resolve()
        known = path.exists() or path in GENERATED
        if not known:
            missing.append(target)
    return missing


@pytest.mark.slow
def test_the_site_builds_with_warnings_as_errors(tmp_path: Path) -> None:
    """`sphinx-build -W --keep-going -n`: an unknown page, a missing heading anchor, a bad directive or a
    reference page the generator cannot write fails here, with Sphinx's own lines."""
    out = tmp_path / "html"
    command = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-n", "-q", "-b", "html"]
    done = subprocess.run(
        [*command, "-d", str(tmp_path / "doctrees"), str(DOCS), str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-6000:] or done.stdout[-6000:]
    for page in ("index", "reference/topics", "reference/parameters", "reference/cli", "reference/refusals"):
        assert (out / f"{page}.html").is_file(), page
    topics_html = (out / "reference" / "topics.html").read_text(encoding="utf-8")
    from pam_interfaces.topics import GRAPH

    literal = '<code class="docutils literal notranslate"><span class="pre">'
    assert all(f"{literal}{topic.name}" in topics_html for topic in GRAPH)


def test_every_page_links_to_pages_that_exist() -> None:
    pages = [p for p in DOCS.rglob("*.md") if "_build" not in p.parts]
    assert len(pages) >= 20, pages  # the how-to, explanation and generated reference pages
    broken = {p.relative_to(ROOT).as_posix(): missing_targets(p) for p in pages}
    assert {page: links for page, links in broken.items() if links} == {}


def test_the_readme_is_short_and_leads_to_each_job_in_one_click() -> None:
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 300
    assert "./setup.sh" in text
    assert "./test.sh" in text  # CI runs the README's test command
    # setup.sh's demo goes to runs/demo_<timestamp>, and the README says so
    assert "runs/demo_$(date" in (ROOT / "setup.sh").read_text(encoding="utf-8")
    assert "runs/demo_<timestamp>" in text
    assert missing_targets(README) == []
    targets = {t.split("#")[0] for t in local_links(README)}
    for job in (
        "docs/howto/install.md",
        "docs/tutorials/first_run.md",
        "docs/tutorials/add_a_law.md",
        "docs/tutorials/real_rig.md",
        "docs/tutorials/campaign.md",
        "docs/tutorials/calibrate.md",
    ):
        assert job in targets, job
    picture = [t for t in targets if t.endswith(".png")]
    assert picture
    assert all((ROOT / p).stat().st_size > 10_000 for p in picture)  # a real plot, not a placeholder


def test_the_parameters_page_has_every_key_of_every_schema_with_its_bounds() -> None:
    from pam_control.laws import law_summaries
    from pam_interfaces.rig import Limits, RigConfig
    from pam_sim.models import model_summaries

    assert set(schema.laws()) == set(law_summaries())  # every law's block schema found
    assert set(schema.models()) == set(model_summaries())
    limits = {row.key: row for row in schema.schema_rows(Limits, "rig.limits")}
    assert len(limits) == 6
    assert limits["rig.limits.pressure_max_pa"].bounds == "> 0, <= 1.2e+06"
    assert limits["rig.limits.pressure_max_pa"].doc.startswith("Pa (gauge)")
    assert limits["rig.limits.safe_pressure_pa"].default == "required"
    rig_keys = [row.key for row in schema.schema_rows(RigConfig, "rig")]
    assert "rig.timing.mode" in rig_keys
    assert "rig.watchdog.stale_periods" in rig_keys
    text = schema.parameters_page()
    for name, law_schema in schema.laws().items():
        rows = schema.schema_rows(law_schema, f"controllers.{name}")
        assert rows, name
        assert all(f"`{row.key}`" in text for row in rows), name
    assert "`plant.params.initial_braid_angle_rad`" in text  # the single PAM's braid angle


@pytest.mark.slow
def test_the_cli_page_lists_every_option_of_every_tool_with_its_help() -> None:
    scripts = [name for name, _, _ in graph.executables()]
    tools = cli.tools()
    assert set(tools) == {s for s in scripts if s.startswith("pam-")}
    assert len(tools) >= 7
    modules = cli.module_tools(ROOT)
    assert {"python -m pam_tools.calibrate.build_cftoc", "python -m pam_tools.calibrate.pwa"} <= set(modules)
    text = cli.cli_page(ROOT)
    options = 0
    for module in [*tools.values(), *modules.values()]:
        parsers = [cli.tool_parser(module)]
        while parsers:
            parser = parsers.pop()
            parsers += cli.subcommands(parser).values()
            for action in cli.arguments(parser):
                assert (action.help or "").strip(), f"{parser.prog} {cli.argument_name(action)}: no help text"
                for option in action.option_strings or [action.dest]:
                    assert f"`{option}" in text, (module, option)
                    options += 1
            for name in cli.subcommands(parser):
                assert cli.subcommand_help(parser, name), f"{parser.prog} {name}: no help text"
    assert options > 60


def test_the_executables_page_is_what_setup_py_installs() -> None:
    from pam_tools.run.executables import CONTROLLERS, console_scripts

    rows = graph.executables()
    assert [name for name, _, _ in rows] == [s.split("=")[0].strip() for s in console_scripts()]
    assert set(CONTROLLERS) <= {name for name, _, _ in rows}
    assert all(what for _, _, what in rows)  # every module has a docstring to say what it is
    listed = graph.executables_list()
    assert len(listed.splitlines()) == len(console_scripts())


def test_the_refusals_page_lists_every_config_error_the_code_raises() -> None:
    sites = refusals.refusal_sites(ROOT)
    raised = sum(
        len(re.findall(r"raise ConfigError\(", path.read_text(encoding="utf-8")))
        for package in refusals.PACKAGES
        for path in (ROOT / package).rglob("*.py")
    )
    config_sites = [s for s in sites if s.error == "ConfigError"]
    assert len(config_sites) == raised > 100
    inside = [s for s in config_sites if s.key == "{prefix}.safe_pressure_pa"]
    assert [s.message for s in inside] == ["must lie inside the pressure range"]
    assert {s.error for s in sites} <= set(refusals.REFUSAL_ERRORS)
    for name in refusals.REFUSAL_ERRORS:  # no error class listed that the code no longer has
        assert any(s.error == name for s in sites), name


def test_a_message_with_values_shows_where_they_go() -> None:
    import ast

    expr = ast.parse('f"{prefix}.x must be >= {low:g}, got {value!r}" + " here"', mode="eval").body
    assert refusals.render(expr) == "{prefix}.x must be >= {low}, got {value} here"


def test_the_generated_pages_are_rewritten_only_when_their_text_changed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import pam_reference

    assert len(generated(tmp_path)) == 7
    pages = {tmp_path / "reference" / "topics.md": graph.topics_page, tmp_path / "list.md": graph.executables_list}
    monkeypatch.setattr(pam_reference, "generated", lambda _: pages)  # two of the seven: the logic, not the cost
    assert write_reference(tmp_path) == list(pages)
    assert write_reference(tmp_path) == []
    (tmp_path / "reference" / "topics.md").write_text("stale\n", encoding="utf-8")
    assert write_reference(tmp_path) == [tmp_path / "reference" / "topics.md"]
    assert "`pressure/applied`" in (tmp_path / "reference" / "topics.md").read_text(encoding="utf-8")


@pytest.mark.parametrize("group", ["pam_rigs.control_laws", "pam_rigs.plant_models"])
def test_every_registered_factory_names_its_schema(group: str) -> None:
    """A law or model added with no return annotation (so no schema for the docs) fails here by name."""
    for ep in entry_points(group=group):
        assert schema.is_schema(schema.constructed_schema(ep.load())), ep.name


def test_the_generated_pages_are_not_committed() -> None:
    """Every file the generator writes is git-ignored: the code, not a stale copy, is what they show."""
    paths = [str(path.relative_to(ROOT)) for path in generated(DOCS)]
    done = subprocess.run(["git", "check-ignore", *paths], cwd=ROOT, capture_output=True, text=True, check=False)
    if done.returncode == 128:
        pytest.skip(f"not a git checkout: {done.stderr.strip()}")
    assert sorted(done.stdout.split()) == sorted(paths)
