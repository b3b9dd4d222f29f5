"""Foxglove layouts of the rigs, `config/foxglove/<rig>.json`, generated from the rig YAMLs.

    python -m pam_tools.live.layout            # rewrites config/foxglove/*.json

Built with foxglove-sdk's layout types (`foxglove.layouts`), so the panel configs are the ones
the Foxglove app reads. A test checks the committed files are what this prints. Per rig, tab
"Tracking": each output against its reference and the error (mm, deg or N), the pressures
setpoint / applied / measured per chamber (bar), the active controller; tab "Regulator":
counters, sensor-to-command latency (realtime), the /diagnostics summary; tab "Operator":
select a controller, emergency stop (service, and the topic), reset.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import foxglove.layouts as fl

from pam_interfaces import topics
from pam_interfaces.display_units import PRESSURE, display_unit
from pam_interfaces.rig import RigConfig, read_rig_file, rig_section
from pam_tools.live.node import ESTOP_SERVICE
from pam_tools.live.view import DIAGNOSTICS, SIGNALS

REGULATOR_COUNTERS = (
    "clipped",
    "slew_limited",
    "stale_events",
    "rejected_nonfinite",
    "rejected_wrong_length",
    "malformed",
)
LATENCY = ("latency_ms_p50", "latency_ms_p99", "latency_ms_max")
WINDOW_S = 10.0


def _plot(title: str, y_label: str, series: list[tuple[str, str]]) -> fl.PlotPanel:
    return fl.PlotPanel(
        title=title,
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(value=path, label=label, enabled=True, timestamp_method="receiveTime")
                for path, label in series
            ],
            y_axis_label=y_label,
            show_legend=True,
            legend_display="floating",
            time_window_mode="sliding",
            following_view_width=WINDOW_S,
            is_synced=True,
        ),
    )


def _row(*panels: Any) -> fl.SplitContainer:
    return fl.SplitContainer(direction="row", items=[fl.SplitItem(content=p) for p in panels])


def _column(*panels: Any) -> fl.SplitContainer:
    return fl.SplitContainer(direction="column", items=[fl.SplitItem(content=p) for p in panels])


def rig_layout(params: dict[str, Any], rig_file: str) -> fl.Layout:
    """The layout of one rig: its outputs, chambers, controllers and namespace."""
    rig = rig_section(params)
    diagnostics = topics.resolve(rig.namespace, DIAGNOSTICS)
    return fl.Layout(
        content=fl.TabContainer(
            tabs=[
                fl.TabItem(title="Tracking", content=_tracking_tab(rig, diagnostics)),
                fl.TabItem(title="Regulator", content=_regulator_tab(diagnostics)),
                fl.TabItem(title="Operator", content=_operator_tab(rig, sorted(params.get("controllers", {})))),
            ]
        ),
        variables={"rig_file": rig_file},
    )


def _tracking_tab(rig: RigConfig, diagnostics: str) -> fl.SplitContainer:
    """Each output against its reference, the main output's error, the pressures, the active controller."""
    ns = rig.namespace
    signals = topics.resolve(ns, SIGNALS)
    outputs = []
    for name in rig.outputs:
        unit = display_unit(name).unit
        base = f"{signals}.outputs.{name}"
        outputs.append(
            _plot(
                f"{name}: reference vs measured ({unit})",
                f"{name} ({unit})",
                [(f"{base}.reference", "reference"), (f"{base}.value", "measured")],
            )
        )
    main = rig.outputs[0]
    error = _plot(
        f"{main}: tracking error ({display_unit(main).unit})",
        f"error ({display_unit(main).unit})",
        [(f"{signals}.outputs.{main}.error", "reference - measured")],
    )
    pressures = _plot(
        f"pressures ({PRESSURE.unit})",
        f"pressure ({PRESSURE.unit})",
        [
            (f"{signals}.pressures_bar.{chamber}.{kind}", f"{chamber} {kind}")
            for chamber in rig.chambers
            for kind in ("setpoint", "applied", "measured")
        ],
    )
    active = fl.RawMessagesPanel(
        title="active controller",
        config=fl.RawMessagesConfig(topic_path=f"{topics.resolve(ns, topics.ACTIVE_CONTROLLER)}.data", font_size=18),
    )
    return _column(
        _row(*outputs[:2]) if len(outputs) > 1 else outputs[0],
        _row(error, pressures),
        _row(active, _regulator_light(diagnostics)),
    )


def _regulator_light(diagnostics: str) -> fl.IndicatorPanel:
    """The regulator's /diagnostics level as a coloured light: ok, failing safe, latched safe."""
    return fl.IndicatorPanel(
        title="regulator",
        config=fl.IndicatorConfig(
            path=f"{diagnostics}.regulator.level",
            style="background",
            fallback_color="#808080",
            fallback_label="no diagnostics yet",
            rules=[
                fl.IndicatorRule(operator="=", raw_value="0", color="#2e7d32", label="ok"),
                fl.IndicatorRule(operator="=", raw_value="1", color="#f9a825", label="watchdog: failing safe"),
                fl.IndicatorRule(operator="=", raw_value="2", color="#c62828", label="latched safe (reset to resume)"),
            ],
        ),
    )


def _regulator_tab(diagnostics: str) -> fl.SplitContainer:
    """The regulator's counters and latency, the /diagnostics summary."""
    counters = _plot("regulator counters", "count", [(f"{diagnostics}.regulator.{k}", k) for k in REGULATOR_COUNTERS])
    latency = _plot(
        "sensor-to-command latency (realtime, ms)",
        "latency (ms)",
        [(f"{diagnostics}.regulator.{k}", k.removeprefix("latency_ms_")) for k in LATENCY],
    )
    summary = fl.DiagnosticsSummaryPanel(
        title="/diagnostics", config=fl.DiagnosticsSummaryConfig(topic_to_render=topics.DIAGNOSTICS, sort_by_level=True)
    )
    return _column(_row(counters, latency), summary)


def _operator_tab(rig: RigConfig, controllers: list[str]) -> fl.SplitContainer:
    """Emergency stop (service and topic), controller selection, release of the service stop, reset."""
    ns = rig.namespace
    select = fl.PublishPanel(
        title=f"select controller ({', '.join(controllers)})",
        config=fl.PublishConfig(
            topic_name=topics.resolve(ns, topics.SELECT_CONTROLLER),
            datatype=topics.STRING,
            button_text="select",
            value=json.dumps({"data": rig.defaults.controller}),
            advanced_view=True,
        ),
    )
    estop = _service_button("EMERGENCY STOP", topics.resolve(ns, ESTOP_SERVICE), "EMERGENCY STOP", "#c62828")
    estop_topic = fl.PublishPanel(
        title="emergency stop (topic)",
        config=fl.PublishConfig(
            topic_name=topics.resolve(ns, topics.EMERGENCY_STOP),
            datatype=topics.BOOL,
            button_text="stop",
            button_color="#c62828",
            value=json.dumps({"data": True}),
            advanced_view=False,
        ),
    )
    reset = _service_button("reset (leave the latched safe state)", topics.resolve(ns, topics.RESET_SERVICE), "reset")
    release = _service_button(
        "release the service stop (then reset)", topics.resolve(ns, topics.RELEASE_STOP_SERVICE), "release"
    )
    return _column(_row(estop, estop_topic), _row(select, release, reset))


def _service_button(title: str, service: str, button: str, color: str | None = None) -> fl.ServiceCallPanel:
    """A Trigger service call with an empty request, 5 s timeout."""
    return fl.ServiceCallPanel(
        title=title,
        config=fl.ServiceCallConfig(
            service_name=service, request_payload="{}", button_text=button, button_color=color, timeout_seconds=5
        ),
    )


def layout_json(rig_file: Path) -> str:
    """The layout file's text for one rig YAML (indented, so diffs stay readable)."""
    layout = rig_layout(read_rig_file(rig_file), f"config/{rig_file.name}")
    return json.dumps(json.loads(layout.to_json()), indent=2) + "\n"


def rig_files(config: Path) -> list[Path]:
    """The rig YAMLs that get a layout: every config/*.yaml with a `rig` section."""
    return [p for p in sorted(config.glob("*.yaml")) if "rig" in read_rig_file(p)]


def main(argv: list[str] | None = None) -> None:
    config = Path(argv[0] if argv else Path(__file__).resolve().parents[2] / "config")
    target = config / "foxglove"
    target.mkdir(exist_ok=True)
    for rig_file in rig_files(config):
        (target / f"{rig_file.stem}.json").write_text(layout_json(rig_file))
        print(target / f"{rig_file.stem}.json", file=sys.stderr)


if __name__ == "__main__":
    main(sys.argv[1:])
