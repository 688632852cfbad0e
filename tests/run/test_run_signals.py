"""SIGINT, SIGTERM and SIGHUP in every phase of ``hil-bench run`` (issue 10, item 4).

Each test starts the CLI, waits for the line the bench prints when a phase
starts (``<scenario>: <phase>`` on stderr, see ``hil_bench.run.runner.PHASES``),
sends the signal, and checks the exit code (128 + n), the report kept so far,
and DISABLE sent whenever anything may have been enabled. No sleeps: the
phases chosen here last until the signal arrives (a long run, a DSP that never
answers), or end at it (the real-time floor's start-up).
"""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import rerun as rr

from hil_bench.bus.isolation import ENV_FLAG, IsolationError, check_isolation, isolated_argv

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "glass_plate_contact.yaml"
NAME = "glass_plate_contact"
LONG = ["--set", "duration_s=600", "--set", "expect.switch=null"]
SIGNALS = [(signal.SIGINT, 130), (signal.SIGTERM, 143), (signal.SIGHUP, 129)]


def signals(quick: signal.Signals | None) -> pytest.MarkDecorator:
    """Every signal in the whole suite; only ``quick`` in the inner loop (``-m "not slow"``):
    one handler serves all three, and each case starts a bench of its own. ``None``: the
    phase's benches start more processes (a child emulator, a recording writer), too
    long for the inner loop."""
    return pytest.mark.parametrize(
        ("signum", "code"),
        [
            pytest.param(n, c, id=f"{n}-{c}", marks=() if n == quick else pytest.mark.slow)
            for n, c in SIGNALS
        ],
    )


WAIT_S = 300.0  # only a hung bench ever gets near this; the tests wait for lines


@dataclass
class Signalled:
    rc: int
    stderr: str
    report: dict[str, Any]
    run_dir: Path


def signalled_run(
    out: Path, args: list[str], phase: str, signum: int, *, wrap=None, env=None, group=False
) -> Signalled:
    """``hil-bench run PAPER args``; at the line announcing ``phase``, send ``signum``
    (with ``group``, to the bench's whole process group, as a terminal does)."""
    argv = [sys.executable, "-m", "hil_bench", "run", str(PAPER), *args, "--out", str(out)]
    proc = subprocess.Popen(
        wrap(argv) if wrap else argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=group,
    )
    lines: queue.Queue[str | None] = queue.Queue()

    def read() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.put(line)
        lines.put(None)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    seen: list[str] = []
    try:
        while True:
            line = lines.get(timeout=WAIT_S)
            if line is None:
                raise AssertionError(f"the bench ended before {phase!r}:\n{''.join(seen)}")
            seen.append(line)
            if line.strip() == f"{NAME}: {phase}":
                break
        if group:
            os.killpg(proc.pid, signum)
        else:
            proc.send_signal(signum)
        proc.wait(timeout=WAIT_S)
    finally:
        proc.kill()
        proc.wait()
    reader.join(WAIT_S)
    while (line := lines.get_nowait() if not lines.empty() else None) is not None:
        seen.append(line)
    stderr = "".join(seen)
    (run_dir,) = out.glob(f"*-{NAME}")
    report = json.loads((run_dir / "report.json").read_text())
    return Signalled(proc.returncode, stderr, report, run_dir)


def check_interrupted(r: Signalled, signum: int, code: int) -> None:
    assert r.rc == code, r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    rep = r.report
    assert rep["aborted"] and not rep["passed"]
    assert rep["abort_reason"] == f"interrupted ({signal.Signals(signum).name})", rep
    assert rep["events"][-1]["kind"] == "disable"


@pytest.mark.slow
@signals(quick=signal.SIGINT)
def test_signal_in_the_loop_disables_keeps_report_and_recording(tmp_path, signum, code):
    r = signalled_run(tmp_path, LONG, "running", signum)
    check_interrupted(r, signum, code)
    stop = r.report["stop"]
    assert stop["disable_sent"] and stop["motors_disabled"] is True
    assert r.report["timing"]["cycles"] >= 1
    list(rr.chunk.RrdReader(str(r.run_dir / "trace.rrd")).stream())  # a complete file


@pytest.mark.slow
@signals(quick=signal.SIGTERM)
def test_signal_while_waiting_for_the_dsp_sends_disable_and_keeps_the_report(
    tmp_path, signum, code
):
    """A hand that never answers: the state is unknown, so DISABLE goes out anyway."""
    nobody = [
        "--emulator",
        "none",
        "--hardware",
        "--interface",
        "virtual",
        "--channel",
        f"nobody-{os.getpid()}",
        "--set",
        "host.enable_timeout_ms=60000",
    ]
    r = signalled_run(tmp_path, [*LONG, *nobody], "waiting for the DSP", signum)
    check_interrupted(r, signum, code)
    assert r.report["stop"]["disable_sent"] is True
    assert r.report["timing"]["cycles"] == 0


@pytest.mark.slow
@signals(quick=signal.SIGHUP)
def test_signal_while_the_realtime_floor_starts_keeps_the_report(tmp_path, signum, code):
    """The concurrent floor's process starts before the bus is opened, so nothing can be
    enabled; the run still ends by the rules, with no floor (it never ran beside a loop)."""
    r = signalled_run(
        tmp_path, [*LONG, "--mode", "realtime"], "starting the real-time floor", signum
    )
    check_interrupted(r, signum, code)
    assert r.report["stop"]["disable_sent"] is False  # no bus yet: nothing was enabled
    assert r.report["timing"]["cycles"] == 0
    assert r.report["timing"]["reference"] is None


def _isolation() -> str | None:
    try:
        check_isolation()
    except IsolationError as exc:  # pragma: no cover - depends on the kernel
        return str(exc)
    return None


@pytest.mark.isolated
@signals(quick=None)
def test_signal_while_the_child_emulator_starts_disables_and_stops_it(tmp_path, signum, code):
    """``--emulator process`` in a private namespace (the bench's own, not ``--isolate``,
    so the signal reaches the run itself): the child has just been started."""
    why = _isolation()
    if why is not None:
        pytest.skip(f"no private netns: {why}")
    child = [
        "--emulator",
        "process",
        "--interface",
        "udp_multicast",
        "--channel",
        "239.74.163.12",
        "--set",
        "host.enable_timeout_ms=60000",
    ]
    r = signalled_run(
        tmp_path,
        [*LONG, *child],
        "waiting for the DSP",
        signum,
        wrap=isolated_argv,
        env={**os.environ, ENV_FLAG: "1"},
    )
    check_interrupted(r, signum, code)
    stop = r.report["stop"]
    assert stop["dsp_state"] in (None, "BOOT", "READY")  # never enabled
    assert stop["disable_sent"] or stop["dsp_state"] is not None  # unknown state: DISABLE
    assert r.report["timing"]["cycles"] == 0


@signals(quick=None)
def test_a_signal_to_the_group_in_realtime_keeps_the_recording_from_the_writer_process(
    tmp_path, signum, code
):
    """The recording's writer process gets the terminal's signal too; it must leave the
    stop to the runner and still write every cycle."""
    r = signalled_run(
        tmp_path,
        [
            "--mode",
            "realtime",
            *LONG,
            "--set",
            "dsp.watchdog_ms=100",
            "--set",
            "host.max_missing_cycles=200",
        ],
        "running",
        signum,
        group=True,
    )
    check_interrupted(r, signum, code)
    rep = r.report
    assert rep["stop"]["motors_disabled"] and rep["recording_error"] is None
    n = sum(
        c.to_record_batch().num_rows
        for c in rr.chunk.RrdReader(str(r.run_dir / "trace.rrd")).stream()
        if str(c.entity_path) == "/actuators/command_nmm" and not c.is_static
    )
    assert n == rep["timing"]["cycles"] >= 1
