"""The local worker pool's processes: forked from a fork server that has imported the bench.

Light on purpose (the standard library and ``hil_bench.bus.isolation`` only): the
command line starts the fork server (``start_server``) before it imports the command,
so the server's imports, the largest part of a pool's start, run on the other core
while this process does its own.
"""

from __future__ import annotations

import multiprocessing
from multiprocessing.context import BaseContext

from hil_bench.bus.isolation import children_shielded

#: What the fork server imports once for every worker it forks: the job's module and
#: what a run imports on first use (the sensor noise's ``numpy.random``, the masked
#: arrays of the classification), so that no worker pays for them again.
PRELOAD = ("hil_bench.experiments.sweep", "numpy.random", "numpy.ma")


def pool_context() -> BaseContext:
    """Workers forked from a fork server that has imported the bench once.

    With ``spawn`` every worker re-imported numpy, cantools, python-can, pydantic and
    the bench (0.8-2.6 s a pool here); a fork server preloaded with ``PRELOAD``
    forks workers that start with all of it, and without the parent's threads
    (which plain ``fork`` would copy mid-state). ``spawn`` where there is no fork server.
    """
    if "forkserver" not in multiprocessing.get_all_start_methods():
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
