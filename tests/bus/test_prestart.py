"""A writer prestarted before the command's imports: adopted, discarded, orphaned, shielded.

Each case runs in a fresh interpreter (a process ``forkable`` allows, as the CLI's
entry is) and reports what it did as lines on its stdout; a warm-up module that
blocks on a FIFO holds the writer inside its imports for as long as a case needs.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

from bench_events import alive, wait_for

from hil_bench.cli import wants_recording

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "glass_plate_contact.yaml"

# The parent side of a case: prestart a writer that imports ``slowwarm`` (it blocks on
# the FIFO ``gate`` once it has made the file ``inside``), then run CASE.
PARENT = """
import os, signal, sys, time
sys.path.insert(0, sys.argv[1])
from hil_bench.bus import spool
spool.prestart("w", ("slowwarm",))
proc = spool._PRESTARTED["w"][0]
print("prestarted", proc.pid, flush=True)
signal.signal(signal.SIGINT, lambda s, f: print("parent got SIGINT", flush=True))
case = sys.argv[2]
def policy(pid):
    return {os.SCHED_IDLE: "idle", os.SCHED_OTHER: "other"}.get(os.sched_getscheduler(pid))
def tasks(pid):
    return sorted({policy(int(t)) for t in os.listdir(f"/proc/{pid}/task")})
def threads(items, flag):  # a writer that starts a thread, as rerun's do, while idle
    import threading
    for _ in items:
        threading.Thread(target=threading.Event().wait, daemon=True).start()
        open(flag, "w").close()
    return "done"
print("prestarted policy", policy(proc.pid), flush=True)
if case == "policy":
    spool._PRESTARTED.pop("w")  # left to run its imports; the rest is about new writers
    late = spool.WriterProcess(list, (), name="late", fork=True, lossless=True)
    print("lossless policy", policy(late.proc.pid), flush=True)
    late.wake()
    print("woken policy", policy(late.proc.pid), flush=True)
    print("closed", late.close(), flush=True)
    rt = spool.WriterProcess(list, (), name="rt", fork=True)
    print("real-time policy", policy(rt.proc.pid), flush=True)
    rt.close()
    proc.kill()
elif case == "threads":
    spool._PRESTARTED.pop("w")
    flag = os.path.join(sys.argv[1], "thread-started")
    w = spool.WriterProcess(threads, (flag,), name="t", fork=True, lossless=True)
    w.send("start a thread")
    while not os.path.exists(flag):  # made by the writer once its thread runs
        time.sleep(0.001)
    print("idle threads", tasks(w.proc.pid), flush=True)
    w.wake()
    print("woken threads", tasks(w.proc.pid), flush=True)
    print("closed", w.close(), flush=True)
    proc.kill()
elif case == "discard":
    spool.discard_prestarted()
    proc.join()
    print("exitcode", proc.exitcode, flush=True)
elif case == "dead":  # killed before adoption (the OOM killer): a new writer instead
    proc.kill()
    proc.join()
    w = spool.WriterProcess(list, (), name="w", fork=True, lossless=True)
    for k in range(3):
        w.send(("item", k))
    print("result", w.close(), flush=True)
else:
    sys.stdin.readline()  # the test's go-ahead
    w = spool.WriterProcess(list, (), name="w", fork=True, lossless=True)
    print("adopted", w.proc.pid, flush=True)
    print("adopted policy", policy(w.proc.pid), flush=True)
    for k in range(3):
        w.send(("item", k))
    print("result", w.close(), flush=True)
    print("exitcode", w.proc.exitcode, flush=True)
"""

SLOWWARM = """
import os, sys
open(os.path.join(os.path.dirname(__file__), "inside"), "w").close()
with open(os.path.join(os.path.dirname(__file__), "gate")) as f:  # blocks until opened
    f.read()
"""


def _start(tmp_path: Path, case: str) -> subprocess.Popen[str]:
    (tmp_path / "slowwarm.py").write_text(SLOWWARM)
    os.mkfifo(tmp_path / "gate")
    return subprocess.Popen(
        [sys.executable, "-c", PARENT, str(tmp_path), case],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        process_group=0,  # a Ctrl-C at a terminal: the whole group
    )


def _line(proc: subprocess.Popen[str], prefix: str) -> str:
    assert proc.stdout is not None
    for line in proc.stdout:
        if line.startswith(prefix):
            return line[len(prefix) :].strip()
    raise AssertionError(f"no {prefix!r} line; exit {proc.wait()}")


def _open_gate(tmp_path: Path, writer: int) -> None:
    """Let the writer's import go on (it must still be in it: no reader, no writer)."""

    def opened() -> bool:
        try:
            fd = os.open(tmp_path / "gate", os.O_WRONLY | os.O_NONBLOCK)
        except OSError:  # ENXIO: nobody reads the FIFO (yet, or any more)
            assert alive(writer), "the prestarted writer died in its imports"
            return False
        os.write(fd, b"go")
        os.close(fd)
        return True

    wait_for(opened, "the writer to read its gate")


def test_an_adopted_prestarted_writer_gets_its_target_and_every_item(tmp_path: Path) -> None:
    proc = _start(tmp_path, "adopt")
    prestarted = _line(proc, "prestarted ")
    assert proc.stdin is not None
    proc.stdin.write("go\n")
    proc.stdin.flush()
    _open_gate(tmp_path, int(prestarted))
    assert _line(proc, "adopted ") == prestarted  # the same process, not a new fork
    assert _line(proc, "adopted policy ") == "idle"  # lock-step: idle CPU until waited for
    assert _line(proc, "result ") == "(True, [('item', 0), ('item', 1), ('item', 2)])"
    assert _line(proc, "exitcode ") == "0"
    assert proc.wait() == 0


def test_lockstep_writers_get_idle_cpu_until_waited_for_real_time_ones_never(
    tmp_path: Path,
) -> None:
    proc = _start(tmp_path, "policy")
    assert _line(proc, "prestarted policy ") == "idle"  # the command's imports win
    assert _line(proc, "lossless policy ") == "idle"  # the loop wins
    assert _line(proc, "woken policy ") == "other"  # waited for: as any process
    assert _line(proc, "closed ") == "(True, [])"
    assert _line(proc, "real-time policy ") == "other"
    assert proc.wait() == 0


def test_a_woken_writer_wakes_the_threads_it_started_while_idle(tmp_path: Path) -> None:
    """A thread starts with its creator's policy, and rerun's writer threads encode and
    write the recording: woken, the writer's every thread competes as any process."""
    proc = _start(tmp_path, "threads")
    assert _line(proc, "idle threads ") == "['idle']"
    assert _line(proc, "woken threads ") == "['other']"
    assert _line(proc, "closed ") == "(True, 'done')"
    assert proc.wait() == 0


def test_a_failed_prestart_fork_leaves_the_writer_to_start_later(monkeypatch) -> None:
    """The prestart is an optimisation: no fork now (EAGAIN) is no error of the command's."""
    from hil_bench.bus import spool

    def no_fork(*args: object) -> None:
        raise BlockingIOError(11, "Resource temporarily unavailable")

    monkeypatch.setattr(spool, "_start", no_fork)
    spool.prestart("never", ())
    assert "never" not in spool._PRESTARTED


def test_a_prestarted_writer_that_died_is_not_adopted(tmp_path: Path) -> None:
    proc = _start(tmp_path, "dead")
    assert _line(proc, "result ") == "(True, [('item', 0), ('item', 1), ('item', 2)])"
    assert proc.wait() == 0


def test_an_unused_prestarted_writer_is_killed_before_it_opens_anything(tmp_path: Path) -> None:
    proc = _start(tmp_path, "discard")
    _line(proc, "prestarted ")
    assert _line(proc, "exitcode ") == str(-signal.SIGKILL)
    assert proc.wait() == 0


def test_a_prestarted_writer_ends_when_its_runner_is_killed_before_adopting_it(
    tmp_path: Path,
) -> None:
    proc = _start(tmp_path, "adopt")
    child = int(_line(proc, "prestarted "))
    wait_for(lambda: (tmp_path / "inside").exists(), "the writer inside its imports")
    proc.kill()
    proc.wait()
    _open_gate(tmp_path, child)  # its imports end; then EOF: nothing to write
    wait_for(lambda: not alive(child), "the orphaned writer to end")


def test_a_ctrl_c_during_a_prestarted_writers_import_is_the_runners_alone(
    tmp_path: Path,
) -> None:
    proc = _start(tmp_path, "adopt")
    prestarted = _line(proc, "prestarted ")
    wait_for(lambda: (tmp_path / "inside").exists(), "the writer inside its imports")
    os.killpg(proc.pid, signal.SIGINT)
    _line(proc, "parent got SIGINT")
    assert proc.stdin is not None
    proc.stdin.write("go\n")
    proc.stdin.flush()
    _open_gate(tmp_path, int(prestarted))
    assert _line(proc, "adopted ") == prestarted
    assert _line(proc, "result ").startswith("(True, [('item', 0)")
    assert proc.wait() == 0


def test_the_cli_prestarts_the_recording_writer_only_for_a_lockstep_run() -> None:
    scenario = str(PAPER)
    assert wants_recording(["run", scenario, "--out", "x"])
    assert wants_recording(["run", scenario, "--mode", "lockstep", "--rt=off"])
    assert not wants_recording(["run", scenario, "--mode", "realtime"])
    assert not wants_recording(["run", scenario, "--mode=realtime"])
    assert not wants_recording(["run", scenario, "--rt", "try"])
    assert not wants_recording(["run", scenario, "--isolate"])
    assert not wants_recording(["run", "--help"])
    assert not wants_recording(["validate", scenario])
    assert not wants_recording([])


# ``hil-bench run`` as the console script runs it, with the pids of the prestarted
# writer and of the recording's writer.
RUN = """
import json, sys
from hil_bench.bus import spool
from hil_bench import cli
seen = {}
prestart = spool.prestart
def spy(name, warm):
    seen["imported_before"] = sorted(m for m in ("click", "can", "numpy", "pydantic")
                                     if m in sys.modules)
    prestart(name, warm)
    seen["prestarted"] = spool._PRESTARTED[name][0].pid
spool.prestart = spy
init = spool.WriterProcess.__init__
def adopt(self, *a, **k):
    init(self, *a, **k)
    seen.setdefault(k["name"], self.proc.pid)
spool.WriterProcess.__init__ = adopt
code = cli.run_main(sys.argv[1:])
print(json.dumps({"code": code, **seen}))
"""


def test_a_lockstep_run_records_through_the_writer_the_cli_prestarted(tmp_path: Path) -> None:
    from hil_bench.output.trace import rrd_problem

    args = ["run", str(PAPER), "-q", "--duration", "0.3", "--out", str(tmp_path)]
    done = subprocess.run(
        [sys.executable, "-c", RUN, *args], cwd=ROOT, capture_output=True, text=True, check=True
    )
    seen = json.loads(done.stdout.strip().splitlines()[-1])
    assert seen["code"] == 0, done.stderr
    assert seen["rerun-writer"] == seen["prestarted"]
    # forked before the command's imports, click's too: the writer's own import of rerun
    # is the command's longest path
    assert seen["imported_before"] == []
    (run_dir,) = tmp_path.iterdir()
    assert rrd_problem(run_dir / "trace.rrd") is None
    report = json.loads((run_dir / "report.json").read_text())
    assert report["recording"] == "trace.rrd" and report["recording_error"] is None
