"""Ctrl-C around runs: sweep and compare workers, soak.

A terminal's Ctrl-C goes to the whole process group, so the commands run in a
session of their own here and get SIGINT by group, as from a terminal. The tests
wait for files the bench writes, never for sleeps. A worker still alive would hold
the stderr pipe open: ``communicate`` returning means none is left.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import queue
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from bench_events import wait_for
from click.testing import CliRunner

from hil_bench.bus.isolation import children_shielded
from hil_bench.cli import main
from hil_bench.experiments import soak as soak_module
from hil_bench.experiments.soak import soak
from hil_bench.scenario.schema import load_scenario

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "glass_plate_contact.yaml"
KE = "plant.plate.stiffness_nmm_per_deg"


def sweep_in_a_session(out: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil_bench",
            "sweep",
            str(PAPER),
            "--set",
            "duration_s=3.0",
            "--set",
            "expect.switch=null",
            "--grid",
            # Enough work that the Ctrl-C surely lands inside the sweep, however fast the
            # pool is (64 lock-step runs of 3 s): a sweep that ended first exits 0, rightly.
            f"{KE}=500:5000:64",
            "--workers",
            "2",
            "--out",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def ctrl_c(proc: subprocess.Popen[str]) -> None:
    with contextlib.suppress(ProcessLookupError):  # it may have finished already
        os.killpg(proc.pid, signal.SIGINT)  # the terminal signals the whole foreground group


def first_line(proc: subprocess.Popen[str]) -> str:
    """The first line on stdout (the sweep's summary); the limit only bounds a hung bench."""
    got: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: got.put(proc.stdout.readline()), daemon=True).start()
    return got.get(timeout=300)


@pytest.mark.parametrize("when", ["starting", "running", "summarised"])
def test_ctrl_c_twice_in_a_sweep_spills_no_traceback(tmp_path, when):
    """Wherever the second Ctrl-C lands, the sweep exits 130, whole, without a traceback.

    ``summarised``: the second comes once the summary is printed, in the exit (where
    it used to end the sweep with click's "Aborted!", exit 1, or kill it by SIGINT
    once the interpreter had put back the default handlers). Under load a second
    Ctrl-C sent right after the first lands there too (``starting``).
    """
    out = tmp_path / "sweep"
    results = out / "results.jsonl"
    proc = sweep_in_a_session(out)
    summary = ""
    try:
        if when == "starting":  # the file is opened just before the workers are started
            wait_for(results.exists, "the sweep to start")
            ctrl_c(proc)
            ctrl_c(proc)
        else:
            wait_for(lambda: results.exists() and results.read_text().strip() != "", "a run")
            ctrl_c(proc)
            if when == "running":  # the second once the first was handled
                wait_for(lambda: (out / "sweep.json").exists() or proc.poll() is not None, "json")
            else:
                summary = first_line(proc)
            ctrl_c(proc)
        rest, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert "Traceback" not in err, err
    assert "Aborted!" not in err, err
    assert proc.returncode == 130, err
    if when == "summarised":  # what finished is summarised, as interrupted
        assert "(INTERRUPTED)" in summary, summary + rest + err
    for line in results.read_text().splitlines():
        json.loads(line)  # what finished is kept, whole


# Run in a fresh interpreter: the first start of multiprocessing's resource tracker in a
# process is the one that unblocks SIGINT in the thread that starts it.
FORK_SERVER_MASK = """
import sys
from multiprocessing import forkserver
from pathlib import Path
from hil_bench.experiments.sweep import JobSpec, execute
paper = Path(sys.argv[1])
text = paper.read_text(encoding="utf-8")
short = ("duration_s=0.05", "expect={}")
execute([JobSpec(i, text, str(paper), short) for i in range(2)], workers=2)
status = Path(f"/proc/{forkserver._forkserver._forkserver_pid}/status").read_text()
print(next(ln.split()[1] for ln in status.splitlines() if ln.startswith("SigBlk:")))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_the_sweeps_fork_server_starts_with_ctrl_c_blocked():
    """The fork server is a fresh interpreter the sweep execs in the terminal's group; a
    Ctrl-C while it starts, before it ignores SIGINT itself, would end it with a "Fatal
    Python error" on the terminal. It never changes its mask, so the mask it has now is the
    one it was started with: SIGINT must be in it (and so in every worker it forks).
    """
    proc = subprocess.run(
        [sys.executable, "-c", FORK_SERVER_MASK, str(PAPER)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout, 16) & (1 << (signal.SIGINT - 1)), proc.stdout


# The mask of the thread that starts the real-time recording's (spawned) writer process.
WRITER_MASK = """
import signal
from multiprocessing import util
from hil_bench.output import trace
seen = []
spawn = util.spawnv_passfds  # where a spawned interpreter is forked and exec'd
def spy(*args):
    seen.append(signal.pthread_sigmask(signal.SIG_BLOCK, []))
    return spawn(*args)
util.spawnv_passfds = spy
trace.ProcessTrace(None).close()
print(*sorted(int(s) for s in seen[-1]))
"""


def test_the_recording_writer_starts_with_the_group_signals_blocked():
    """The same for a real-time run's recording writer: its explicit start of the resource
    tracker had unblocked SIGINT and SIGTERM just before the writer was spawned."""
    proc = subprocess.run(
        [sys.executable, "-c", WRITER_MASK], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    blocked = {int(s) for s in proc.stdout.split()}
    assert blocked >= {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}, proc.stdout


def test_a_ctrl_c_while_children_start_is_handled_once_they_have_started():
    """The main thread blocks SIGINT while it starts children, but another thread does not:
    the Ctrl-C is delivered there and its handler would run in the main thread half-way
    through a start (a worker started but not yet known to the pool, so never stopped).
    The other thread (started before the block, so SIGINT is not blocked in it) sends the
    signal to itself: it is delivered before ``pthread_kill`` returns, and the main thread
    takes its pending handler on when it takes the interpreter back."""
    seen: list[str] = []
    go, sent = threading.Event(), threading.Event()

    def handler(signum: int, frame: object) -> None:
        seen.append("handled")
        raise KeyboardInterrupt

    def ctrl_c_in_another_thread() -> None:
        go.wait()
        signal.pthread_kill(threading.get_ident(), signal.SIGINT)
        sent.set()

    old = signal.signal(signal.SIGINT, handler)
    thread = threading.Thread(target=ctrl_c_in_another_thread)
    thread.start()
    try:
        with pytest.raises(KeyboardInterrupt), children_shielded(tracker=False):
            go.set()
            sent.wait()
            thread.join()
            seen.append("started")
    finally:
        go.set()
        thread.join()
        signal.signal(signal.SIGINT, old)
    assert seen == ["started", "handled"]


def test_an_interrupted_soak_does_not_pass(monkeypatch):
    """Stopped between two runs, the soak is interrupted: it must not say PASS."""
    sc = load_scenario(PAPER, ["duration_s=0.05", "expect={}"])
    stop = threading.Event()

    def on_sample(s):
        if s.run == 3:
            stop.set()  # after the third run, before the fourth starts

    res = soak(sc, runs=10, stop=stop, on_sample=on_sample)
    assert res.runs == 3
    assert res.interrupted
    assert not res.passed
    assert any(c["name"] == "soak.completed" and not c["passed"] for c in res.checks)


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_soak_stops_on_sigterm_and_sighup_with_their_exit_codes(monkeypatch, tmp_path, sig, code):
    """The signal arrives after the first run (sent from the soak's own progress)."""
    real = soak_module.soak

    def soak_then_signal(*args, **kwargs):
        shown = kwargs["on_sample"]

        def on_sample(s):
            shown(s)
            if s.run == 1:
                os.kill(os.getpid(), sig)

        return real(*args, **{**kwargs, "on_sample": on_sample})

    soak_cli = importlib.import_module("hil_bench.cli.soak")  # the package re-exports `soak`
    monkeypatch.setattr(soak_cli, "run_soak", soak_then_signal)
    out = tmp_path / "soak.json"
    args = [
        "soak",
        str(PAPER),
        "--runs",
        "50",
        "--set",
        "duration_s=0.05",
        "--set",
        "expect={}",
        "--json",
        str(out),
    ]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == code, res.output
    assert "INTERRUPTED" in res.output and "PASS " not in res.output.splitlines()[-1]
    doc = json.loads(out.read_text())
    assert doc["interrupted"] and not doc["passed"] and doc["runs"] < 50


class _Exec(Exception):
    """Raised by the spy instead of starting the child."""


def _mask_at_exec(monkeypatch: pytest.MonkeyPatch, module: object) -> list[set[int]]:
    """Record the calling thread's signal mask (a child inherits it) at each ``Popen``."""
    seen: list[set[int]] = []

    def spy(*args: object, **kwargs: object) -> None:
        seen.append({int(s) for s in signal.pthread_sigmask(signal.SIG_BLOCK, [])})
        raise _Exec

    monkeypatch.setattr(module, "Popen", spy)
    return seen


def test_the_reference_floor_starts_with_ctrl_c_blocked(monkeypatch):
    """The floor is a fresh interpreter in the terminal's group: a Ctrl-C while it starts,
    before it ignores SIGINT, put a KeyboardInterrupt traceback on its stderr."""
    from hil_bench.run import floor

    seen = _mask_at_exec(monkeypatch, floor.subprocess)
    with pytest.raises(_Exec):
        floor.ReferenceFloor(period_us=1000).start()
    assert seen and signal.SIGINT in seen[0]
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, [])  # lifted after


def test_the_emulator_process_starts_with_ctrl_c_blocked(monkeypatch, tmp_path):
    """The same for ``--emulator process``: the traceback went into emulator.log."""
    from hil_bench.run import peer

    seen = _mask_at_exec(monkeypatch, peer.subprocess)
    sc = load_scenario(ROOT / "scenarios" / "realtime_contact.yaml")
    with pytest.raises(_Exec):
        peer.ProcessEmulator(sc, peer.private_virtual_bus(), tmp_path)
    assert seen and signal.SIGINT in seen[0]


def test_an_emulator_started_during_a_ctrl_c_stops_cleanly(tmp_path):
    """The child's half: a Ctrl-C that came while it started (pending, blocked since the
    exec) is taken by its own handler once that is in: a clean stop, no traceback."""
    sent = tmp_path / "sent"

    def ctrl_c_pending() -> None:  # pragma: no cover - runs in the child before exec
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        os.kill(os.getpid(), signal.SIGINT)
        sent.write_text("1")

    proc = subprocess.run(
        [sys.executable, "-m", "hil_bench.run.firmware_emulator", "--interface", "virtual"],
        preexec_fn=ctrl_c_pending,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert sent.exists()
    assert proc.returncode == 0, proc.stderr
    assert "signal SIGINT: stopping" in proc.stderr
    assert "Traceback" not in proc.stderr
