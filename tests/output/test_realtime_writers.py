"""Real time: no writer thread in the loop's process; a writer that falls behind loses
batches, counted and reported, and never holds up the loop."""

from __future__ import annotations

import os
import pickle
import signal
import threading
from pathlib import Path

import numpy as np
import rerun as rr

from hil_bench.output.trace import SERIES, ProcessTrace, TraceBuffer
from hil_bench.run.runner import RunOptions, run_scenario
from hil_bench.scenario.schema import load_scenario

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "glass_plate_contact.yaml"
# the in-process emulator's DSP thread runs beside the loop under the same policy
ALLOWED_THREADS = {"firmware-emulator"}


def test_a_realtime_loop_runs_with_no_writer_thread_in_its_process(tmp_path: Path) -> None:
    """Regression: the traffic log's thread and the recording queue's feeder thread ran in
    the loop's process at normal priority; preempted holding the GIL, they stalled it."""
    seen: list[set[str]] = []
    before = set(threading.enumerate())  # other tests' threads in this process are not the run's

    def on_phase(name: str) -> None:
        if name == "running":  # after the first cycle: every writer has had items
            seen.append({t.name for t in threading.enumerate() if t not in before})

    sc = load_scenario(PAPER, ["mode=realtime", "dsp.watchdog_ms=100"])
    r = run_scenario(
        sc,
        RunOptions(out_dir=tmp_path, handle_sigint=False, duration_s=0.05, on_phase=on_phase),
    )
    assert seen and seen[0] <= ALLOWED_THREADS, seen
    assert r.report.traffic_log == "traffic.log" and r.report.recording == "trace.rrd"
    assert not r.report.artifact_errors and r.report.recording_error is None


def _rows(n: int) -> TraceBuffer:
    buf = TraceBuffer(n)
    buf.data[:] = 0.0
    buf.data[:, 0] = np.arange(n) * 1e-3
    return buf


def test_batches_a_stalled_recording_writer_cannot_take_are_dropped_and_reported(
    tmp_path: Path,
) -> None:
    trace = ProcessTrace(tmp_path / "trace.rrd", flush_rows=100)
    trace._writer.sender.backlog_bytes = 0  # only the pipe's own buffer
    pid = trace._writer.proc.pid
    os.kill(pid, signal.SIGSTOP)  # the writer falls behind: it reads nothing
    n = 0
    try:
        while trace.dropped == 0:
            assert n < 1_000_000, "a 1 MiB pipe never filled"
            buf = _rows(100)
            buf.rows = 100
            trace._flushed = 0
            trace.rows_ready(buf)
            n += 1
        dropped = trace.dropped
    finally:
        os.kill(pid, signal.SIGCONT)
    trace.close()
    assert dropped > 0
    assert isinstance(trace.error, RuntimeError)
    assert f"{dropped} row batches or events not recorded" in str(trace.error)
    # what was not dropped is in the file, and the file is complete
    per_entity = 0
    for chunk in rr.chunk.RrdReader(str(tmp_path / "trace.rrd")).stream():
        if str(chunk.entity_path) == "/" + next(iter(SERIES)) and not chunk.is_static:
            per_entity += chunk.to_record_batch().num_rows
    assert per_entity == 100 * (n - dropped)


def test_a_lockstep_recording_waits_for_a_stalled_writer_and_loses_nothing(
    tmp_path: Path,
) -> None:
    """Lock-step has no deadline: a writer that falls behind (here: stopped) is waited for,
    so the recording never depends on the machine's load. Regression: the forked lock-step
    writer shared the real-time pipe's drops."""
    trace = ProcessTrace(tmp_path / "trace.rrd", flush_rows=100, fork=True, lossless=True)
    sender = trace._writer.sender
    sender.backlog_bytes = 0  # only the pipe's own buffer
    batch = _rows(100)
    batch.rows = 100
    per_batch = len(pickle.dumps(("rows", batch.data[:100], 0, None)))
    batches = 2 * (1 << 20) // per_batch + 4  # twice what the pipe holds
    pid = trace._writer.proc.pid
    os.kill(pid, signal.SIGSTOP)  # the writer reads nothing until the loop has waited

    def loop() -> None:  # stands in for the run's loop, which blocks when the pipe is full
        for _ in range(batches):
            trace._flushed = 0
            trace.rows_ready(batch)

    sending = threading.Thread(target=loop)
    try:
        sending.start()
        while sender.waits == 0 and sending.is_alive():  # the event: the loop had to wait
            sending.join(0.01)
    finally:
        os.kill(pid, signal.SIGCONT)
    sending.join()
    waited = sender.waits
    trace.close()
    assert waited > 0
    assert trace.dropped == 0
    assert trace.error is None, trace.error
    per_entity = 0
    for chunk in rr.chunk.RrdReader(str(tmp_path / "trace.rrd")).stream():
        if str(chunk.entity_path) == "/" + next(iter(SERIES)) and not chunk.is_static:
            per_entity += chunk.to_record_batch().num_rows
    assert per_entity == 100 * batches


_SLOW_WRITERS = """
import json, os, sys
from pathlib import Path
from hil_bench.bus import spool, trafficlog
from hil_bench.output import trace
from hil_bench.run.runner import RunOptions, Runner
from hil_bench.scenario.schema import load_scenario

gate_r, gate_w = os.pipe()

def gated(target):
    def run(items, *args):
        os.read(gate_r, 1)  # in the forked writer: nothing read until the loop is done
        return target(items, *args)
    return run

spool.PIPE_BYTES = 1 << 16
trace._write_recording = gated(trace._write_recording)
trafficlog._write_log = gated(trafficlog._write_log)

def on_phase(name):
    if name == "stopping":  # the loop has ended: let both writers start
        os.write(gate_w, b"go")

out = Path(sys.argv[2])
runner = Runner(load_scenario(sys.argv[1]), RunOptions(out_dir=out, on_phase=on_phase))
rep = runner.run().report
senders = [runner.trace._writer.sender, runner.canlog._proc.sender]
print(json.dumps({
    "lockstep": runner.lockstep,
    "peak": [s.peak_backlog_bytes for s in senders],
    "waits": [s.waits for s in senders],
    "dropped": [s.dropped for s in senders],
    "passed": rep.passed,
    "recording_error": rep.recording_error,
    "artifact_errors": list(rep.artifact_errors),
    "frames": rep.frames.sent + rep.frames.received,
    "logged": len((out / "traffic.log").read_text().splitlines()),
}))
"""


def test_lockstep_writers_slow_to_start_never_hold_up_the_loop(tmp_path: Path) -> None:
    """The forked writers start slowly (the recording's imports rerun): here neither reads
    a byte until the loop has ended. Through pipes of the default 64 KiB (where the 1 MiB
    ``F_SETPIPE_SZ`` is refused) a 3 s run's rows and frames wait in the loop's bounded
    backlog and are handed over as the writers catch up: the loop never waits on them,
    and the run still ends with every row and frame written. In a fresh interpreter: the
    writers are forked only from a process with no other thread."""
    import json
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-c", _SLOW_WRITERS, str(PAPER), str(tmp_path / "run")],
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    got = json.loads(done.stdout.splitlines()[-1])
    assert got["lockstep"]
    assert all(peak > 1 << 16 for peak in got["peak"])  # the pipes were full
    assert got["waits"] == [0, 0]
    assert got["dropped"] == [0, 0]
    assert got["passed"] and got["recording_error"] is None and not got["artifact_errors"]
    assert got["logged"] == got["frames"]
