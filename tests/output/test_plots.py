"""Figures: PNG plus SVG, axes in words with units, the scenario's own operating point."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from matplotlib.figure import Figure
from matplotlib.layout_engine import ConstrainedLayoutEngine

from hil_bench.experiments.sweep import KFI_KEY, Axis, SweepResult
from hil_bench.output.plots import PlainLogFormatter, axis_label, sweep_figure

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "glass_plate_contact.yaml"
KE_KEY = "plant.plate.stiffness_nmm_per_deg"


def _result(axes: list[Axis], overrides: list[str]) -> SweepResult:
    n = 1
    for a in axes:
        n *= len(a.values)
    records = [{"index": i, "verdict": "stable" if i % 2 else "oscillating"} for i in range(n)]
    return SweepResult("glass_plate_contact", str(PAPER), axes, overrides, records, n)


def _axis(key: str, values: tuple[float, ...], spacing: str = "log10") -> Axis:
    return Axis(key, values, tuple(map(str, values)), spacing)


def test_axis_labels_are_words_with_units():
    assert axis_label(KE_KEY) == "Environment stiffness K_e [N·mm/deg]"
    assert axis_label(KFI_KEY) == "integral torque gain K_fi [per sample]"
    assert axis_label("controller.contact.threshold_nmm") == "contact threshold [N·mm]"


@pytest.mark.slow
def test_sweep_map_is_png_and_svg_with_labels_and_the_operating_point(tmp_path):
    result = _result(
        [_axis(KE_KEY, (100.0, 1000.0, 10000.0)), _axis(KFI_KEY, (0.01, 0.1, 1.0))],
        [f"{KE_KEY}=700"],
    )
    png = sweep_figure(result, tmp_path / "sweep.png")
    assert png is not None and png.read_bytes()[:4] == b"\x89PNG"
    svg = (tmp_path / "sweep.svg").read_text(encoding="utf-8")
    assert "Environment stiffness K_e [N·mm/deg]" in svg
    assert "integral torque gain K_fi [per sample]" in svg
    assert KE_KEY not in svg and KFI_KEY not in svg
    # the scenario's own K_e (overridden to 700) and K_fi (its default 0.1)
    assert "this scenario (700, 0.1)" in svg


def test_one_axis_strip_marks_the_scenario_value(tmp_path):
    result = _result([_axis(KE_KEY, (100.0, 1000.0, 10000.0))], [])
    sweep_figure(result, tmp_path / "strip.png")
    svg = (tmp_path / "strip.svg").read_text(encoding="utf-8")
    assert "this scenario: 500" in svg  # glass_plate_contact's plate stiffness


def test_log_ticks_are_plain_text_not_mathtext(tmp_path):
    """Parsing mathtext tick labels was a third of drawing the map; they are text now."""
    result = _result(
        [_axis(KE_KEY, (100.0, 1000.0, 10000.0)), _axis(KFI_KEY, (0.01, 0.1, 1.0))], []
    )
    sweep_figure(result, tmp_path / "sweep.png")
    svg = (tmp_path / "sweep.svg").read_text(encoding="utf-8")
    for label in ("10²", "10³", "10⁴", "10⁻²", "10⁻¹", "10⁰"):
        assert f">{label}<" in svg, label
    assert "mathdefault" not in svg


def test_plain_log_labels_say_what_mathtext_said():
    fmt = PlainLogFormatter()
    assert [fmt(v) for v in (100.0, 0.01, 1.0)] == ["10²", "10⁻²", "10⁰"]
    assert (
        fmt._non_decade_format("", 10, math.log10(0.2), False) == r"$\mathdefault{2\times10^{-1}}$"
    )
    minor = PlainLogFormatter(labelOnlyBase=False)
    fig = Figure()
    ax = fig.subplots()
    ax.set_xscale("log")
    ax.set_xlim(0.1, 0.5)  # under a decade: the minor ticks are labelled too
    minor.set_axis(ax.xaxis)
    minor.set_locs([0.2, 0.3])
    assert minor(0.2) == "2×10⁻¹"


def test_the_layout_is_computed_once_for_both_copies(tmp_path, monkeypatch):
    calls = []
    execute = ConstrainedLayoutEngine.execute

    def counted(self, fig):
        calls.append(fig)
        return execute(self, fig)

    monkeypatch.setattr(ConstrainedLayoutEngine, "execute", counted)
    result = _result([_axis(KE_KEY, (100.0, 1000.0, 10000.0))], [])
    sweep_figure(result, tmp_path / "strip.png")
    assert (tmp_path / "strip.svg").exists()
    assert len(calls) == 1
