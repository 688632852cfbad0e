"""``hil-bench``: the command line, a thin shell over the library (one module per command).

Exit codes: 0 every check passed; 1 a check failed or a run aborted; 2 bad
input or set-up (a malformed scenario, an unknown bus, a missing peer);
130 interrupted by Ctrl-C (the report and recording so far are kept).
"""

from __future__ import annotations

import gc
import os
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # at run time through ``__getattr__``, with click
    from hil_bench.cli.group import LazyGroup as LazyGroup
    from hil_bench.cli.group import main as main
    from hil_bench.cli.group import resume_collector as resume_collector

# name -> (module, attribute): a command's module is imported only when it runs, so
# ``hil-bench run`` never pays for sweep/compare/soak (Dask, plots, experiments).
COMMANDS = {
    "run": ("hil_bench.cli.run", "run"),
    "soak": ("hil_bench.cli.soak", "soak"),
    "validate": ("hil_bench.cli.validate", "validate"),
    "list": ("hil_bench.cli.listing", "list_scenarios"),
    "dbc": ("hil_bench.cli.dbc", "dbc"),
    "replay": ("hil_bench.cli.replay", "replay"),
    "compare": ("hil_bench.cli.compare", "compare"),
    "sweep": ("hil_bench.cli.sweep", "sweep"),
    "params": ("hil_bench.cli.params", "params"),
    "interfaces": ("hil_bench.cli.interfaces", "interfaces"),
    "identify": ("hil_bench.cli.identify", "identify"),
    "twin": ("hil_bench.cli.twin", "twin"),
}
#: Commands whose local worker pool forks from a fork server (``sweep`` forks its own
#: process instead: it records nothing and has no bus).
POOL_COMMANDS = frozenset({"compare"})


def _option(args: list[str], name: str) -> str | None:
    """The last value of option ``name`` in ``args`` (``--name v`` or ``--name=v``)."""
    found = None
    for a, value in zip(args, [*args[1:], ""], strict=True):
        if a == name:
            found = value
        elif a.startswith(name + "="):
            found = a.partition("=")[2]
    return found


def wants_pool(args: list[str]) -> bool:
    """Whether ``POOL_COMMANDS``' ``args`` will start a local pool, read before click does.

    Only a hint: a wrong yes costs the fork server's start on the other core, a wrong no
    leaves the pool to start it later. No pool for help, Dask, or one worker.
    """
    if any(a in ("-h", "--help") or a.split("=")[0] == "--dask" for a in args):
        return False
    workers = _option(args, "--workers")
    return workers != "1" if workers is not None else (os.cpu_count() or 1) > 1


#: What the recording's writer needs: imported by a prestarted one while this process
#: imports the command. A file is written through rerun's core
#: (``hil_bench.output.rrdcore``), a viewer fed through rerun's SDK.
RECORDING_IMPORTS = ("rerun_bindings", "pyarrow", "hil_bench.output.rrdcore")
RECORDING_IMPORTS_SDK = ("rerun", "hil_bench.output.trace")


def recording_imports(args: list[str]) -> tuple[str, ...]:
    """What a prestarted writer for ``args`` imports (read before click does, a hint: the
    writer imports what it lacks when it starts)."""
    viewer = any(a == "--spawn" or a.split("=")[0] == "--connect" for a in args)
    # ``hil_bench.output.rrdcore.WRITER_ENV``, not imported here: it imports numpy
    sdk = os.environ.get("HIL_BENCH_RECORDING_WRITER", "").strip().lower() == "sdk"
    return RECORDING_IMPORTS_SDK if viewer or sdk else RECORDING_IMPORTS


def wants_recording(args: list[str]) -> bool:
    """Whether ``args`` are a ``run`` whose recording a forked writer will write (lock-step),
    read before click does. Only a hint: a wrong yes costs a writer importing rerun on the
    other core, killed unused at the end; a wrong no, the writer's imports during the run.
    Not for help, ``--isolate`` (the run is a child's), or real time asked for on the
    command line (a spawned writer). A scenario whose own ``mode`` is real time is such a
    wrong yes: its file is read only later."""
    if not args or args[0] != "run":
        return False
    if any(a in ("-h", "--help", "--isolate") for a in args):
        return False
    return _option(args, "--mode") != "realtime" and _option(args, "--rt") in (None, "off")


# Commands that close and flush every artifact (report, traffic log, recording, JUnit,
# a sweep's results and figures) before they return, so the interpreter's teardown
# (≈0.12 s for ``run``, 0.7-1.1 s for a sweep with matplotlib loaded) can be skipped.
FAST_EXIT = frozenset({"run", "validate", "list", "dbc", "replay", "params", "interfaces", "sweep"})


def run_main(args: list[str] | None = None) -> object:
    """``main`` as the console script runs it; returns the exit code (``benchmarks/``)."""
    gc.disable()  # until the command is imported (``group.resume_collector``)
    argv = sys.argv[1:] if args is None else args
    if wants_recording(argv):
        from hil_bench.bus.isolation import forkable
        from hil_bench.bus.spool import RECORDING_WRITER, prestart

        # before the imports, click's too: the writer's own imports (rerun's core, or
        # its SDK for a viewer) overlap them
        if forkable():
            prestart(RECORDING_WRITER, recording_imports(argv))
    from hil_bench.cli.group import LazyGroup, main

    LazyGroup.collector_paused = True
    try:
        main.main(args=args, prog_name="hil-bench")
    except SystemExit as exc:
        return exc.code
    except ImportError as exc:
        from hil_bench.core.kernel_choice import KernelChoiceError  # never imports the plant

        if not isinstance(exc, KernelChoiceError):
            raise
        print(f"hil-bench: {exc}", file=sys.stderr)  # bad set-up: one line, exit 2
        return 2
    finally:
        if "hil_bench.bus.spool" in sys.modules:
            from hil_bench.bus.spool import discard_prestarted

            discard_prestarted()
    return 0


def __getattr__(name: str) -> Any:
    """The click group's names (``main``, ``LazyGroup``, ``resume_collector``), imported
    with click on first use: the entry itself does not import click."""
    if name in ("main", "LazyGroup", "resume_collector"):
        from hil_bench.cli import group

        return getattr(group, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def entry() -> None:
    """The console script: ``main``, then, after one of ``FAST_EXIT``, flush and ``os._exit``."""
    code = run_main()
    from hil_bench.cli.group import LazyGroup

    if LazyGroup.invoked not in FAST_EXIT or "multiprocessing.resource_tracker" in sys.modules:
        # a spawned writer process (real time), a fork server or Dask started the resource
        # tracker: a normal exit lets multiprocessing's finalizers end it. A forked writer
        # or sweep worker needs no tracker, and has been joined.
        raise SystemExit(code)
    if code is not None and not isinstance(code, int):
        print(code, file=sys.stderr)
        code = 1
    logging = sys.modules.get("logging")  # python-can's, if the command imported it
    if logging is not None:
        logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code or 0)
