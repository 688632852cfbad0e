"""Runner and emulator in two processes on a real cross-process bus.

This machine has no SocketCAN, so the bus is python-can's udp_multicast, and
every test here runs it inside a private network namespace (``--isolate``):
nothing can leave the machine. Tests wait for lines the bench writes (the
emulator's pid and state changes, commands in the traffic log) and report files,
never for sleeps, wall-clock bounds or a scan of the process list.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import rerun as rr
from bench_events import alive, emulator_pid, log_has, parent_pid, wait_for, wait_for_cycles

from hil_bench.bus.isolation import IsolationError, check_isolation

ROOT = Path(__file__).resolve().parents[2]
PAPER = str(ROOT / "scenarios" / "glass_plate_contact.yaml")

try:
    check_isolation()
    ISOLATION = None
except IsolationError as exc:  # pragma: no cover - depends on the kernel
    ISOLATION = str(exc)

pytestmark = [
    pytest.mark.crossprocess,
    pytest.mark.slow,
    pytest.mark.skipif(ISOLATION is not None, reason=f"no private netns: {ISOLATION}"),
]


def bench(args: list[str], out: Path, **kw) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "hil_bench", "run", PAPER, "--isolate", "--out", str(out), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


UDP = [
    "--emulator",
    "process",
    "--interface",
    "udp_multicast",
    "--mode",
    "realtime",
    "--set",
    "host.reference_floor_max_s=0.5",
]


@pytest.mark.realtime
def test_two_processes_realtime_over_isolated_udp_multicast(tmp_path):
    proc = bench(
        [
            *UDP,
            "--channel",
            "239.74.163.11",
            "--set",
            "host.max_missing_cycles=100",
            "--duration",
            "1.0",
            "-q",
            "--set",
            "dsp.watchdog_ms=100",
        ],
        tmp_path,
    )
    out, err = proc.communicate(timeout=120)
    run_dir = next(p for p in tmp_path.iterdir() if p.is_dir())
    rep = json.loads((run_dir / "report.json").read_text())
    log = (run_dir / "emulator.log").read_text()
    assert "READY->ENABLED" in log, log
    t = rep["timing"]
    if proc.returncode == 0:  # the whole second: every measure is there
        assert rep["passed"] and "ENABLED->READY: disable requested" in log, log
        assert rep["frames"]["sent"] > 100
        assert t["round_trip_us"]["p50"] > 0
        ref = (t["reference"] or {}).get("lateness_us") or {}  # or the bench said why not
        assert ref.get("p99") is not None or "no reference floor in this run" in err, err
    else:  # under load a starved loop ends early: run out of data, or the plant faulted
        assert proc.returncode == 1 and rep["aborted"], out + err
        reason = rep["abort_reason"]
        assert "no valid sensor data" in reason or reason.startswith("DSP fault:"), reason
        assert rep["stop"]["motors_disabled"], rep["stop"]  # the bench saw the motors off
        assert "state ENABLED" not in log.splitlines()[-1], log
    assert rep["host"]["placement"] == "process"
    assert rep["bus"].startswith("udp_multicast:239.74.163.11")
    # both ways, whatever the load: a busy machine skips cycles, it does not lose the link
    f = rep["frames"]
    assert f["sent"] > 0 and f["received"] > f["sent"] and f["missing"] < f["sent"]
    assert t["lateness_us"]["p99"] is not None
    assert not alive(emulator_pid(tmp_path))  # no orphan


def test_dead_peer_exits_non_zero_naming_the_bus(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "hil_bench",
            "run",
            PAPER,
            "--isolate",
            "--out",
            str(tmp_path),
            "--emulator",
            "none",
            "--hardware",
            "--interface",
            "udp_multicast",
            "--channel",
            "239.74.163.12",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "no DSP answered on bus udp_multicast:239.74.163.12" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_killing_the_emulator_aborts_the_run_and_keeps_the_data(tmp_path):
    proc = bench(
        [
            *UDP,
            "--channel",
            "239.74.163.13",
            "--set",
            "host.max_missing_cycles=50",
            "--set",
            "duration_s=120",
            "--set",
            "expect.switch=null",
            "--set",
            "dsp.watchdog_ms=200",
            "-q",
        ],
        tmp_path,
    )
    try:
        wait_for_cycles(tmp_path, 1, proc)  # the first cycle: less time for the load to end it
        os.kill(emulator_pid(tmp_path), signal.SIGKILL)
        _, err = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == 1, err
    run_dir = next(p for p in tmp_path.iterdir() if p.is_dir())
    rep = json.loads((run_dir / "report.json").read_text())
    assert rep["aborted"]
    reason = rep["abort_reason"]
    # detected by the process exit (polled every cycle) or by the missing-data limit
    assert "emulator process exited" in reason or "sensor data for 51" in reason, reason
    list(rr.chunk.RrdReader(str(run_dir / "trace.rrd")).stream())
    assert (run_dir / "traffic.log").stat().st_size > 0


def test_killing_the_runner_lets_the_watchdog_disable_the_motors(tmp_path):
    proc = bench(
        [
            *UDP,
            "--channel",
            "239.74.163.14",
            "--set",
            "dsp.watchdog_ms=40",
            # The host must not stop itself (a DISABLE) before the kill: a loaded machine's
            # stall of 50 cycles did that once in 11 runs, and then the DSP never faults.
            "--set",
            "host.max_missing_cycles=10000",
            "--set",
            "duration_s=120",
            "--set",
            "expect.switch=null",
            "-q",
        ],
        tmp_path,
    )
    try:
        wait_for_cycles(tmp_path, 1, proc)  # at its 1st cycle: a child still starting
        emu = emulator_pid(tmp_path)
        os.kill(parent_pid(emu), signal.SIGKILL)  # the runner started the emulator
        proc.communicate(timeout=300)
        wait_for(lambda: log_has(tmp_path, "stopped:"), "the emulator to stop")
    finally:
        proc.kill()
    log = next(tmp_path.glob("*/emulator.log")).read_text()
    assert "ENABLED->FAULT: no valid command for" in log, log
    gap_ms = float(log.split("no valid command for ")[1].split(" ms")[0])
    assert gap_ms >= 40.0  # it tripped on its own 40 ms watchdog, not on the kill
    assert "state FAULT" in log.splitlines()[-1]
    wait_for(lambda: not alive(emu), "the emulator process to end")


def test_a_frozen_emulator_sigstop_then_sigcont_ends_in_a_safe_stop(tmp_path):
    """The DSP process freezes (SIGSTOP) until the host has run out of valid data,
    stopped safely and written its report; once thawed (SIGCONT) the DSP finds the
    host's DISABLE (or its own watchdog) and takes the motors off."""
    proc = bench(
        [
            *UDP,
            "--channel",
            "239.74.163.15",
            "--set",
            "duration_s=120",
            "--set",
            "expect.switch=null",
            # Limits a loaded machine's stalls stay within, so that the freeze ends the
            # run: it lasts until the report, however long the host takes to get there.
            "--set",
            "host.max_missing_cycles=100",
            "--set",
            "dsp.watchdog_ms=1000",
            "-q",
        ],
        tmp_path,
    )
    try:
        wait_for_cycles(tmp_path, 1, proc)  # the DSP is ENABLED from the first command on
        emu = emulator_pid(tmp_path)
        os.kill(emu, signal.SIGSTOP)
        wait_for(lambda: any(tmp_path.glob("*/report.json")), "the host's report")
        os.kill(emu, signal.SIGCONT)
        _, err = proc.communicate(timeout=300)
        wait_for(lambda: log_has(tmp_path, "stopped:"), "the emulator to stop")
    finally:
        proc.kill()
    assert proc.returncode == 1, err
    run_dir = next(p for p in tmp_path.iterdir() if p.is_dir())
    rep = json.loads((run_dir / "report.json").read_text())
    assert rep["aborted"]
    assert "sensor data for 101" in rep["abort_reason"], rep["abort_reason"]
    log = (run_dir / "emulator.log").read_text()
    assert "ENABLED->READY: disable requested" in log or "ENABLED->FAULT" in log, log
    assert "state ENABLED" not in log.splitlines()[-1]
    list(rr.chunk.RrdReader(str(run_dir / "trace.rrd")).stream())
