"""Who writes a lock-step run's recording: a forked writer process, or a thread.

The loop's process does not import rerun (most of a command's start-up); the file
holds the same data from either writer.
"""

from __future__ import annotations

import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
import rerun as rr

from hil_bench.run import runner
from hil_bench.run.runner import RunOptions, run_scenario
from hil_bench.scenario.schema import load_scenario

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "glass_plate_contact.yaml"
# Measured on the wall clock, or stamped with it: differ between any two runs.
WALL_DEPENDENT = {"/__properties", "/timing/compute_us", "/events/start"}


def _content(path: Path) -> Counter[tuple[str, bool, str]]:
    """Every row's entity and data, without row ids and log times (new in every file).

    Rows, not chunks: where rerun's batcher cuts the logged events depends on timing.
    """
    out: Counter[tuple[str, bool, str]] = Counter()
    for ch in rr.chunk.RrdReader(str(path)).stream():
        if ch.entity_path in WALL_DEPENDENT:
            continue
        batch = ch.to_record_batch()
        cols = [n for n in batch.schema.names if "RowId" not in n and "log_time" not in n]
        for row in batch.select(cols).to_pylist():
            out[(ch.entity_path, ch.is_static, str(row))] += 1
    return out


def test_the_forked_writer_records_what_the_thread_writer_records(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    sc = load_scenario(PAPER)
    files = {}
    for forked in (False, True):
        monkeypatch.setattr(runner, "forkable", lambda forked=forked: forked)
        out = tmp_path / ("forked" if forked else "thread")
        r = run_scenario(sc, RunOptions(out_dir=out, duration_s=0.5, handle_sigint=False))
        assert r.report.recording_error is None and not r.report.artifact_errors
        files[forked] = _content(out / "trace.rrd")
    assert len(files[True]) > 10  # the signals and the events, not an empty file
    assert files[True] == files[False]


@pytest.mark.slow
def test_a_lockstep_run_leaves_rerun_to_its_writer_process(tmp_path: Path) -> None:
    code = f"""
import sys
from pathlib import Path
from hil_bench.output.trace import rrd_problem
from hil_bench.run.runner import RunOptions, run_scenario
from hil_bench.scenario.schema import load_scenario
out = Path({str(tmp_path)!r})
r = run_scenario(load_scenario({str(PAPER)!r}), RunOptions(out_dir=out, duration_s=0.2))
print(r.report.recording_error, rrd_problem(out / "trace.rrd"), "rerun" in sys.modules)
"""
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300
    )
    assert done.stdout.split() == ["None", "None", "False"], done.stderr
