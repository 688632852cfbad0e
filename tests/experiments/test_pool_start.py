"""Worker pools start cheaply: a sweep forks its own process, compare's fork server starts
before the command's imports, a sweep's figure is imported while the last runs end.
Each checked by the order of events, in a fresh interpreter (this one has imported
everything already)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hil_bench.cli import wants_pool

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "glass_plate_contact.yaml"


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["x.yaml", "--grid", "a=1,2", "--workers", "2"], True),
        (["x.yaml", "--workers=3"], True),
        (["x.yaml", "--workers", "1"], False),
        (["x.yaml", "--workers=1"], False),
        (["x.yaml", "--help"], False),
        (["-h"], False),
        (["x.yaml", "--dask", "local"], False),
        (["x.yaml", "--dask=tcp://h:8786"], False),
        (["x.yaml", "--grid", "controller.gains.kfi_per_sample=1"], True),  # cores > 1
    ],
)
def test_wants_pool_reads_the_options_that_decide(
    args: list[str], expected: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("os.cpu_count", lambda: 2)
    assert wants_pool(args) is expected


def test_one_core_and_no_workers_option_is_serial(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("os.cpu_count", lambda: 1)
    assert not wants_pool(["x.yaml", "--grid", "a=1,2"])
    assert wants_pool(["x.yaml", "--grid", "a=1,2", "--workers", "2"])


# Records, at the fork server's start, whether the command's module was imported yet.
EARLY_SERVER = """
import json, sys
from multiprocessing import forkserver
from hil_bench import cli
from hil_bench.experiments import pool
seen = []
start = pool.start_server
def spy():
    seen.append("hil_bench.cli.compare" in sys.modules)
    start()
pool.start_server = spy
code = cli.run_main(sys.argv[1:])
print(json.dumps({"code": code, "seen": seen, "pid": forkserver._forkserver._forkserver_pid}))
"""


def _early(*args: str) -> dict[str, object]:
    proc = subprocess.run(
        [sys.executable, "-c", EARLY_SERVER, *args],
        capture_output=True,
        text=True,
        timeout=300,
    )
    return dict(json.loads(proc.stdout.splitlines()[-1]))


@pytest.mark.crossprocess
def test_the_fork_server_starts_before_the_compare_command_is_imported(tmp_path: Path) -> None:
    # a missing file exits 2 after the command's import: the server had started before it
    out = _early("compare", str(tmp_path / "none.yaml"), "--workers", "2")
    assert out["code"] == 2
    assert out["seen"] == [False]
    assert out["pid"] is not None


@pytest.mark.crossprocess
def test_no_fork_server_for_help_one_worker_or_a_sweep(tmp_path: Path) -> None:
    missing = str(tmp_path / "none.yaml")
    for args in (
        ["compare", "--help"],
        ["compare", missing, "--workers", "1"],
        ["sweep", missing, "--grid", "seed=1,2", "--workers", "2"],
    ):
        out = _early(*args)
        assert out["seen"] == [], args
        assert out["pid"] is None, args


# Whether the figure's module was imported when each record came in; the fork server's pid.
TAIL_IMPORT = """
import json, sys
from multiprocessing import forkserver
from pathlib import Path
from hil_bench.experiments.sweep import parse_grid, run_sweep
paper, out = Path(sys.argv[1]), Path(sys.argv[2])
seen = []
def progress(done, total, rec):
    seen.append("hil_bench.output.plots" in sys.modules)
short = ("duration_s=0.05", "expect={}")
run_sweep(paper, parse_grid(["seed=1:4:4"]), base_overrides=short, out_dir=out, workers=2,
          progress=progress)
print(json.dumps([seen, forkserver._forkserver._forkserver_pid]))
"""


@pytest.mark.crossprocess
def test_the_figure_is_imported_once_a_core_is_idle(tmp_path: Path) -> None:
    """4 runs on 2 workers: after the 3rd record only one run is left, so a core is free
    (the module is imported after that record's progress line)."""
    proc = subprocess.run(
        [sys.executable, "-c", TAIL_IMPORT, str(PAPER), str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    seen, server = json.loads(proc.stdout.splitlines()[-1])
    assert seen == [False, False, False, True]
    assert server is None  # the workers were forked from the sweep's own process
    assert (tmp_path / "sweep.png").exists()


FORKED_SWEEP = """
import json, sys
from pathlib import Path
from hil_bench.experiments import pool, sweep
methods = []
real = pool.pool_context
def spy(**kw):
    ctx = real(**kw)
    methods.append(ctx.get_start_method())
    return ctx
sweep.pool_context = spy
short = ("duration_s=0.3", "expect={}")
axes = sweep.parse_grid(["seed=1,2,3"])
_, specs = sweep.prepare_sweep(Path(sys.argv[1]), axes, short)
forked = sweep.run_sweep(Path(sys.argv[1]), axes, base_overrides=short, workers=2)
print(json.dumps({"methods": methods, "same": forked.records == sweep.execute(specs, workers=1)}))
"""


@pytest.mark.crossprocess
def test_workers_forked_from_the_sweep_give_the_serial_records() -> None:
    """In a fresh interpreter (this one has threads and rerun loaded): the sweep's pool is
    forked from its own process, and its records are the serial ones."""
    proc = subprocess.run(
        [sys.executable, "-c", FORKED_SWEEP, str(PAPER)], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out == {"methods": ["fork"], "same": True}


def test_a_process_with_rerun_loaded_forks_no_pool(monkeypatch: pytest.MonkeyPatch) -> None:
    """rerun's SDK runs native threads ``threading`` does not count: a copy would inherit
    them mid-state, so the fork server serves (a library caller who recorded first)."""
    from hil_bench.bus import isolation
    from hil_bench.experiments import pool

    monkeypatch.setattr(isolation.threading, "active_count", lambda: 1)
    monkeypatch.setitem(sys.modules, "rerun", sys.modules.get("rerun") or object())
    assert not isolation.forkable()
    assert pool.pool_context(fork=True).get_start_method() != "fork"
    monkeypatch.delitem(sys.modules, "rerun")
    monkeypatch.delitem(sys.modules, "rerun_bindings", raising=False)
    assert isolation.forkable()


# The console script with an atexit hook: printed only if the interpreter exits normally.
ENTRY = """
import atexit, sys
atexit.register(lambda: print("normal exit"))
from hil_bench.cli import entry
sys.argv = ["hil-bench", *sys.argv[1:]]
entry()
"""


@pytest.mark.crossprocess
def test_a_sweep_skips_the_interpreters_teardown_once_its_files_are_closed(tmp_path: Path) -> None:
    """The teardown took 0.7-1.1 s with matplotlib loaded; the forked workers started no
    resource tracker, so nothing is left for it to do."""
    args = [str(PAPER), "--grid", "seed=1,2", "--set", "duration_s=0.05", "--set", "expect={}"]
    proc = subprocess.run(
        [sys.executable, "-c", ENTRY, "sweep", *args, "--workers", "2", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "normal exit" not in proc.stdout
    assert "results:" in proc.stdout  # the summary was flushed before the exit
    assert "leaked" not in proc.stderr  # no resource tracker to complain
    summary = json.loads((tmp_path / "sweep.json").read_text(encoding="utf-8"))
    assert summary["finished"] == 2
    assert (tmp_path / "sweep.png").exists() and (tmp_path / "sweep.svg").exists()


PRELOADED = """
import sys
from hil_bench.cli.common import ctrl_c_once
from hil_bench.experiments import pool
with ctrl_c_once():
    before = set(sys.modules)
    pool.pool_context(fork=True)
    print(sorted(set(sys.modules) - before))
"""


@pytest.mark.crossprocess
def test_a_forked_pool_imports_nothing_once_ctrl_c_is_handled() -> None:
    """numpy.random's Cython modules swallow a KeyboardInterrupt raised while they
    initialise: imported at the pool's start, under ``ctrl_c_once``, a Ctrl-C was lost
    there (and every later one, SIG_IGN being set): the sweep ran to its end, exit 0."""
    proc = subprocess.run([sys.executable, "-c", PRELOADED], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().splitlines()[-1] == "[]"
