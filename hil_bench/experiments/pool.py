"""The local worker pool's processes: copies of a process that has imported the bench.

Light on purpose (the standard library and ``hil_bench.bus.isolation`` only): the
command line starts the fork server (``start_server``) before it imports a command
that will need it (``compare``), so the server's imports, the largest part of a
pool's start, run on the other core while this process does its own.
"""

from __future__ import annotations

import importlib
import multiprocessing
import sys
from multiprocessing.context import BaseContext

from hil_bench.bus.isolation import children_shielded, forkable

#: What a worker needs before its first run, imported once by the fork server or by the
#: process that is forked: the job's module and what a run imports on first use (the
#: sensor noise's ``numpy.random``; ``numpy.ma``, which ``np.percentile`` imports), so
#: that no worker pays for them again.
PRELOAD = ("hil_bench.experiments.sweep", "numpy.random", "numpy.ma")


def pool_context(*, fork: bool = False) -> BaseContext:
    """Workers forked from this process (``fork``) or from a fork server that has imported
    the bench once.

    With ``spawn`` every worker re-imported numpy, cantools, python-can, pydantic and
    the bench (0.8-2.6 s a pool here); a fork server preloaded with ``PRELOAD``
    forks workers that start with all of it, and without the parent's threads
    (which plain ``fork`` would copy mid-state). ``fork``: the caller says its process
    holds nothing a copy must not inherit (no recording, no bus); it is then forked
    directly while it has no other thread (``forkable``: none of rerun's either), so
    that no second interpreter imports the bench at all (≈0.7 s of CPU a pool).
    ``spawn`` where there is neither.
    """
    methods = multiprocessing.get_all_start_methods()
    if fork and "fork" in methods and forkable():
        for name in PRELOAD:
            importlib.import_module(name)
        sys.stdout.flush()  # else each copy would write what is buffered again as it ends
        sys.stderr.flush()
        return multiprocessing.get_context("fork")
    if "forkserver" not in methods:
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(list(PRELOAD))
    return ctx


def start_server() -> None:
    """Start the fork server now, with Ctrl-C blocked as the pool would start it.

    It is the one the pool then uses (one per process); it starts once and goes when
    this process does, so starting it for a command that ends up needing no pool costs
    only the other core's time.
    """
    ctx = pool_context()
    if ctx.get_start_method() != "forkserver":
        return
    from multiprocessing import forkserver

    with children_shielded():
        forkserver.ensure_running()
