"""``--isolate`` passes SIGINT, SIGTERM and SIGHUP to the inner run, once, and exits with
the inner run's code, not with its own signal death (which a shell shows as 241/247).

The inner program stands in for a run: it writes ``ready`` to a file once its
handlers are in place (the event the test waits for), records every signal it gets
and exits 128 + N, or it just dies of the signal.
"""

from __future__ import annotations

import functools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil_bench.bus.isolation import (
    IsolationError,
    check_isolation,
    child_of_this_process,
    die_with_parent,
    exit_code,
)

try:
    check_isolation()
    ISOLATION = None
except IsolationError as exc:  # pragma: no cover - depends on the kernel
    ISOLATION = str(exc)

needs_netns = pytest.mark.skipif(ISOLATION is not None, reason=f"no private netns: {ISOLATION}")

INNER = r"""
import os, signal, sys, time
path, mode = sys.argv[1], sys.argv[2]
def note(text):
    with open(path, "a") as f:
        f.write(text + "\n")
def on_signal(signum, frame):
    note(signal.Signals(signum).name)
    if mode == "handle":
        time.sleep(0.2)  # a second copy of the signal would be recorded meanwhile
        sys.exit(128 + signum)
if mode == "handle":
    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, on_signal)
else:
    signal.signal(signal.SIGINT, signal.SIG_DFL)
note("ready %d" % os.getpid())
while True:
    signal.pause()
"""

WRAPPER = (
    "import sys; from hil_bench.bus.isolation import run_isolated; "
    "sys.exit(run_isolated(sys.argv[1:]))"
)


def wrapped(record: Path, mode: str) -> subprocess.Popen[str]:
    """The wrapper in a session of its own, as a shell's foreground job would be."""
    return subprocess.Popen(
        [sys.executable, "-c", WRAPPER, sys.executable, "-c", INNER, str(record), mode],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def wait_ready(record: Path, proc: subprocess.Popen[str]) -> int:
    """The inner pid, once the inner program has its handlers in place."""
    for _ in range(2400):  # the event is the line; the count only bounds a hung child
        if record.exists() and record.read_text().startswith("ready"):
            return int(record.read_text().split()[1])
        if proc.poll() is not None:
            raise AssertionError(f"wrapper ended early: {proc.communicate()}")
        time.sleep(0.05)
    raise AssertionError("the inner program never became ready")


def test_exit_code_of_a_signal_death_is_128_plus_the_signal():
    assert exit_code(-signal.SIGTERM) == 143 and exit_code(-signal.SIGKILL) == 137
    assert exit_code(0) == 0 and exit_code(130) == 130


@needs_netns
@pytest.mark.parametrize(
    ("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143), (signal.SIGHUP, 129)]
)
@pytest.mark.parametrize("mode", ["handle", "die"])
def test_isolate_passes_the_signal_on_and_exits_with_the_inner_code(tmp_path, sig, code, mode):
    record = tmp_path / "inner.txt"
    proc = wrapped(record, mode)
    try:
        inner = wait_ready(record, proc)
        os.kill(proc.pid, sig)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == code, err
    if mode == "handle":
        assert record.read_text().splitlines()[1:] == [sig.name]
    with pytest.raises(ProcessLookupError):
        os.kill(inner, 0)  # the inner run is gone, not orphaned


@needs_netns
def test_ctrl_c_at_the_terminal_reaches_the_inner_run_once(tmp_path):
    """The terminal signals the whole foreground process group: wrapper and run."""
    record = tmp_path / "inner.txt"
    proc = wrapped(record, "handle")
    try:
        wait_ready(record, proc)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert record.read_text().splitlines()[1:] == ["SIGINT"]
    assert "Traceback" not in err


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PDEATHSIG is Linux's")
def test_a_child_whose_parent_died_before_it_was_set_up_ends_at_once():
    """Regression: a runner killed while its child was still starting left an orphan
    (the death signal is armed only after the fork, and a parent already gone never
    sends it). A child that finds another parent than the one that started it ends."""
    gone = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    dead_pid = int(gone.stdout)  # a pid that is not this test's: the "dead" parent
    cmd = [sys.executable, "-c", "print('ran')"]
    orphan = subprocess.run(
        cmd,
        preexec_fn=functools.partial(die_with_parent, dead_pid),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert orphan.returncode == -signal.SIGTERM and orphan.stdout == ""
    child = subprocess.run(
        cmd, preexec_fn=child_of_this_process(), capture_output=True, text=True, timeout=120
    )
    assert child.returncode == 0 and child.stdout == "ran\n"
