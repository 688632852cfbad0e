"""A private network namespace for cross-process virtual CAN (``--isolate``).

python-can's ``udp_multicast`` is the only cross-process virtual bus on a
kernel without SocketCAN. Its traffic must never leave the machine
(docs/design.md §5), so the whole bench (runner and emulator process) is re-run
inside a fresh network namespace with only ``lo`` in it: ``unshare -rn``
(user + network namespace; works unprivileged where user namespaces are
allowed; as root without the user namespace, which would cost the
capabilities real time needs), ``lo`` up with multicast on, and a route for
224.0.0.0/4 via ``lo``. Nothing in such a namespace can reach another host.
"""

from __future__ import annotations

import contextlib
import functools
import os
import shutil
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Collection, Iterator
from types import FrameType

ENV_FLAG = "HIL_BENCH_ISOLATED"

_SETUP = (
    "ip link set lo up && ip link set lo multicast on && "
    'ip route add 224.0.0.0/4 dev lo && exec "$@"'
)


class IsolationError(Exception):
    """A private network namespace cannot be made here; the message says why."""


def die_with_parent(parent_pid: int | None = None) -> None:  # pragma: no cover - in the child
    """Linux: SIGTERM this child when its parent dies (kept across exec), so no orphans.

    ``parent_pid`` is the parent's pid when it started this child. A parent that dies
    before the ``prctl`` never signals; the child then finds another parent and ends at
    once (SIGTERM to itself), so a killed runner cannot leave a child behind."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGTERM))  # PDEATHSIG
    except OSError:
        pass
    if parent_pid is not None and os.getppid() != parent_pid:
        os.kill(os.getpid(), signal.SIGTERM)


def child_of_this_process() -> Callable[[], None]:
    """A ``preexec_fn`` for ``subprocess.Popen``: the child dies with this process."""
    return functools.partial(die_with_parent, os.getpid())


@contextlib.contextmanager
def children_shielded(
    signals: Collection[int] = (signal.SIGINT,), *, tracker: bool = True
) -> Iterator[None]:
    """Start child processes inside: none of them, nor this process, is cut short by ``signals``.

    A terminal's Ctrl-C goes to the whole group: an interpreter still starting would die
    of it with a "Fatal Python error" before it could ignore it, so ``signals`` are
    blocked (a mask survives fork and exec). ``tracker``: multiprocessing's resource
    tracker is started here too (it ignores SIGINT and SIGTERM itself, not SIGHUP), and
    the block renewed: its first start unblocks SIGINT and SIGTERM in the calling thread,
    which let the sweep's fork server start unshielded.

    In the main thread the Python handlers of ``signals`` are also deferred to the end:
    other threads do not block them, and a handler raising ``KeyboardInterrupt`` half-way
    through a start would leave a child nobody stops (or land in a callback that can only
    print it). The first signal that came runs its handler when the block ends.
    """
    came: list[int] = []
    deferred: dict[int, Callable[[int, FrameType | None], object]] = {}
    if threading.current_thread() is threading.main_thread():
        for sig in signals:
            handler = signal.getsignal(sig)
            if callable(handler):
                deferred[sig] = handler
                signal.signal(sig, lambda signum, frame: came.append(signum))
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, signals)
        try:
            if tracker:
                from multiprocessing import resource_tracker

                resource_tracker.ensure_running()
                signal.pthread_sigmask(signal.SIG_BLOCK, signals)  # what its start unblocked
            yield
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
    finally:
        for sig, handler in deferred.items():
            signal.signal(sig, handler)
        if came:
            deferred[came[0]](came[0], None)


def shield_lifted(signals: Collection[int] = (signal.SIGINT,)) -> None:
    """The child's half of ``children_shielded``: its own handlers of ``signals`` are in,
    so they may come now (one that came while it started is handled at once)."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, signals)


def isolated_argv(argv: list[str]) -> list[str]:
    """``argv`` wrapped to run inside a fresh private network namespace."""
    for tool in ("unshare", "ip"):
        if shutil.which(tool) is None:
            raise IsolationError(f"--isolate needs the '{tool}' command (util-linux / iproute2)")
    if not sys.platform.startswith("linux"):
        raise IsolationError("--isolate needs Linux network namespaces")
    # Already root: a bare network namespace. A user namespace (-r) would drop the
    # init namespace's CAP_SYS_NICE and CAP_IPC_LOCK, so --rt could get no SCHED_FIFO.
    user = [] if os.geteuid() == 0 else ["--map-root-user"]
    return ["unshare", *user, "--net", "sh", "-c", _SETUP, "sh", *argv]


def check_isolation() -> None:
    """Raise ``IsolationError`` unless a namespace with multicast on lo can be made."""
    try:
        proc = subprocess.run(isolated_argv(["true"]), capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise IsolationError(f"cannot create a private network namespace: {exc}") from None
    if proc.returncode != 0:
        raise IsolationError(
            "cannot create a private network namespace (unshare -rn): "
            + (proc.stderr.strip() or f"exit {proc.returncode}")
        )


#: Signals the wrapper passes on to the inner run, which decides what they mean.
FORWARDED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def exit_code(returncode: int) -> int:
    """A child's ``returncode`` as a shell reports it: death by signal N is 128 + N."""
    return 128 - returncode if returncode < 0 else returncode


def run_isolated(argv: list[str]) -> int:
    """Run ``argv`` in a private namespace and return its exit code.

    The inner run has a process group of its own, so a Ctrl-C at the terminal reaches
    it once, through this wrapper; SIGINT, SIGTERM and SIGHUP are passed on as they
    come. The exit code is the inner run's (130, 143, 129 when it handles the signal;
    128 + N when it dies of it), never this wrapper's own signal death.
    """
    check_isolation()
    env = {**os.environ, ENV_FLAG: "1"}
    child: list[subprocess.Popen[bytes]] = []
    early: list[int] = []  # signals that came before the child existed

    def forward(signum: int, frame: FrameType | None) -> None:
        if child:
            child[0].send_signal(signum)  # a no-op once it has ended
        else:
            early.append(signum)

    old = {sig: signal.signal(sig, forward) for sig in FORWARDED}
    try:
        proc = subprocess.Popen(
            isolated_argv(argv), env=env, preexec_fn=child_of_this_process(), process_group=0
        )
        child.append(proc)
        for signum in early:
            proc.send_signal(signum)
        return exit_code(proc.wait())
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


#: Modules known to run native threads of their own once used, which
#: ``threading.active_count`` does not see: rerun's SDK (its recording streams).
#: numpy's OpenBLAS pool is not among them: it re-forms itself in a child
#: (``pthread_atfork``).
NATIVE_THREAD_MODULES = ("rerun", "rerun_bindings")


def forkable() -> bool:
    """Whether this process can be forked: POSIX, no other Python thread, and no module
    loaded whose native threads a copy would inherit mid-state (a fork copies only the
    calling thread; a lock another thread holds would stay held in the copy)."""
    return (
        hasattr(os, "fork")
        and threading.active_count() == 1
        and not any(name in sys.modules for name in NATIVE_THREAD_MODULES)
    )
