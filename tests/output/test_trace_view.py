"""The recording as a user opens it: compact chunks, units, one colour per kind, named modes."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import rerun as rr
import rerun.blueprint as rrb
from click.testing import CliRunner

from hil_bench.cli import main
from hil_bench.output.trace import KIND_COLOURS, MODE_ENTITY, SERIES, TITLES, blueprint
from hil_bench.run.runner import RunOptions, run_scenario
from hil_bench.scenario.schema import load_scenario

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "glass_plate_contact.yaml"
RERUN_CLI = Path(sys.executable).parent / "rerun"  # installed with rerun-sdk


@pytest.fixture(scope="module")
def contact_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("trace")
    r = run_scenario(
        load_scenario(PAPER), RunOptions(out_dir=out, duration_s=2.0, handle_sigint=False)
    )
    assert r.report.recording_error is None
    chunks = list(rr.chunk.RrdReader(str(out / "trace.rrd")).stream())
    return out, r.report, chunks


def test_each_signal_entity_is_one_compact_chunk(contact_run):
    _, rep, chunks = contact_run
    per_entity: dict[str, list[int]] = {}
    for ch in chunks:
        if not ch.is_static:
            per_entity.setdefault(str(ch.entity_path), []).append(ch.to_record_batch().num_rows)
    for entity in SERIES:
        assert per_entity["/" + entity] == [rep.timing.cycles] == [2000], entity


def _rerun_cli(args: list[str], config_dir: Path) -> subprocess.CompletedProcess[str]:
    """The rerun CLI with its analytics off, in a config folder of the test's own (the CLI
    must never try to reach its analytics service from a test)."""
    env = {**os.environ, "XDG_CONFIG_HOME": str(config_dir), "XDG_DATA_HOME": str(config_dir)}
    subprocess.run(
        [str(RERUN_CLI), "analytics", "disable"], env=env, capture_output=True, timeout=120
    )
    return subprocess.run(
        [str(RERUN_CLI), *args], env=env, capture_output=True, text=True, timeout=120, check=True
    )


def test_rerun_rrd_stats_does_not_call_the_file_unoptimized(contact_run, tmp_path):
    out, _, _ = contact_run
    assert RERUN_CLI.exists()
    res = _rerun_cli(["rrd", "stats", str(out / "trace.rrd")], tmp_path)
    text = res.stdout + res.stderr
    assert "num_chunks" in text  # it did analyse the file
    assert "unoptimized" not in text


def _static_series(chunks) -> dict[str, tuple[list[str], list[int]]]:
    out = {}
    for ch in chunks:
        rb = ch.to_record_batch()
        if ch.is_static and "SeriesLines:names" in rb.schema.names:
            names = rb.column("SeriesLines:names").to_pylist()[0]
            colours = rb.column("SeriesLines:colors").to_pylist()[0]
            out[str(ch.entity_path)] = (names, colours)
    return out


def test_one_colour_per_signal_kind_in_every_view(contact_run):
    _, _, chunks = contact_run
    series = _static_series(chunks)
    colour_of_kind: dict[str, set[int]] = {}
    for entity, specs in SERIES.items():
        names, colours = series["/" + entity]
        assert names == [n for n, _, _ in specs]
        for (_, _, kind), colour in zip(specs, colours, strict=True):
            colour_of_kind.setdefault(kind, set()).add(colour)
    assert all(len(c) == 1 for c in colour_of_kind.values()), colour_of_kind
    assert len({next(iter(c)) for c in colour_of_kind.values()}) == len(colour_of_kind)
    # measured and desired appear in several views, always with the same colour
    assert sum(k == "measured" for s in SERIES.values() for _, _, k in s) == 4
    r, g, b = KIND_COLOURS["desired"]
    assert colour_of_kind["desired"] == {(r << 24) | (g << 16) | (b << 8) | 0xFF}


def test_the_control_mode_is_written_by_name(contact_run):
    _, rep, chunks = contact_run
    texts = [
        t
        for ch in chunks
        if str(ch.entity_path) == "/" + MODE_ENTITY
        for t in ch.to_record_batch().column("TextLog:text").to_pylist()
    ]
    flat = [x for t in texts for x in (t if isinstance(t, list) else [t])]
    assert flat[0] == "abduction: position, flexion: position"
    assert "flexion: position -> torque" in flat
    assert rep.switch.count >= 1


def _views(container) -> list[rrb.TimeSeriesView]:
    out = []
    for x in container.contents:
        if isinstance(x, rrb.TimeSeriesView):
            out.append(x)
        elif isinstance(x, rrb.Horizontal | rrb.Vertical | rrb.Grid | rrb.Tabs):
            out += _views(x)
    return out


def test_views_have_units_and_compare_overlays_both_controllers():
    single = _views(blueprint([""]).root_container)
    assert [v.name for v in single] == list(TITLES.values())
    assert all("[" in v.name and v.name.endswith("]") for v in single)
    both = _views(blueprint(["controller1", "controller2"]).root_container)
    assert len(both) < 2 * len(single)  # fewer views than one per run and signal
    for v in both:
        assert v.name.endswith("Controller 1 vs Controller 2")
        assert any("/controller1/" in c for c in v.contents)
        assert any("/controller2/" in c for c in v.contents)


def test_spawn_without_a_display_says_so_in_one_line_and_runs(tmp_path):
    res = CliRunner().invoke(
        main,
        [
            "run",
            str(PAPER),
            "--duration",
            "0.05",
            "--out",
            str(tmp_path),
            "-q",
            "--spawn",
        ],
        env={"DISPLAY": None, "WAYLAND_DISPLAY": None},
    )
    assert res.exit_code == 0, res.output
    notes = [line for line in res.output.splitlines() if "--spawn" in line]
    assert len(notes) == 1 and "no display" in notes[0]
    assert "grpc" not in res.output.lower()
    assert len(list(tmp_path.glob("*/trace.rrd"))) == 1
