"""The console entry point: lazy command imports, and a fast exit that loses nothing."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import rerun as rr

from hil_bench.output.trace import SERIES

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_run_leaves_every_artifact_complete_after_the_fast_exit(tmp_path):
    """``entry`` ends with os._exit: the report, the recording (footer) and the traffic
    log must all be flushed and closed before it."""
    proc = subprocess.run(
        [sys.executable, "-m", "hil_bench", "run", str(ROOT / "scenarios/glass_plate_contact.yaml"),
         "--duration", "0.3", "--out", str(tmp_path), "--junit", str(tmp_path / "j.xml"), "-q"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "glass_plate_contact" in proc.stdout  # stdout flushed before the exit
    (run_dir,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    rep = json.loads((run_dir / "report.json").read_text())
    rows: dict[str, int] = {}
    for chunk in rr.chunk.RrdReader(str(run_dir / "trace.rrd")).stream():
        if not chunk.is_static and not str(chunk.entity_path).startswith("/events"):
            p = str(chunk.entity_path)
            rows[p] = rows.get(p, 0) + chunk.to_record_batch().num_rows
    assert all(rows.get("/" + e) == rep["timing"]["cycles"] == 300 for e in SERIES), rows
    frames = rep["frames"]["sent"] + rep["frames"]["received"]
    lines = (run_dir / "traffic.log").read_text().splitlines()
    assert len(lines) == frames > 0
    assert (tmp_path / "j.xml").read_bytes().rstrip().endswith(b">")


def test_exit_codes_survive_the_fast_exit(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nduration_s: -1\n")
    proc = subprocess.run(
        [sys.executable, "-m", "hil_bench", "validate", str(bad)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2 and "duration_s" in proc.stderr


def test_run_does_not_import_the_other_commands():
    code = (
        "import sys\n"
        "from hil_bench.cli import main\n"
        "main.get_command(None, 'run')\n"
        "print(sorted(m for m in sys.modules if m.startswith('hil_bench.experiments')"
        " or m in ('hil_bench.cli.sweep', 'hil_bench.cli.compare', 'hil_bench.cli.soak')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_the_collector_is_off_for_the_start_up_and_on_for_the_command():
    """``entry`` turns the cyclic collector off until the command's module is imported,
    then freezes what the start-up made and turns it back on: the run itself collects."""
    code = (
        "import atexit, gc, sys\n"
        "from hil_bench.cli import entry\n"
        "atexit.register(lambda: print(gc.isenabled(), gc.get_freeze_count()))\n"
        "sys.argv = ['hil-bench', 'soak', '--help']\n"  # not a fast exit: atexit runs
        "entry()\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    enabled, frozen = out.stdout.split()[-2:]
    assert enabled == "True"
    assert int(frozen) > 10_000  # the imported modules' objects
