"""A command's first Ctrl-C, remembered apart from the exception that carries it.

Commands that keep what finished (sweep, compare) turn the first Ctrl-C into a
``KeyboardInterrupt`` and ignore later ones (``once``). An exception can be lost on
its way up: code that swallows exceptions while it runs (a Cython module's
initialisation does) swallows a ``KeyboardInterrupt`` raised in it too, and the
command would run to its end as if no Ctrl-C had come, exit 0, with every later
Ctrl-C ignored. So the handler also sets a latch, and where a command's results
come in, ``stop_if_came`` raises the interrupt again if it was lost: the command
stops at its next result at the latest, whatever swallowed the first.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

_came = False


def came() -> bool:
    """Whether a Ctrl-C came inside the present ``once``."""
    return _came


def stop_if_came() -> None:
    """Raise ``KeyboardInterrupt`` if a Ctrl-C came: called as each result is kept.

    The interrupt that was delivered is caught above the result loop, so no result
    comes in after it; reaching here after a Ctrl-C means it was lost on the way.
    """
    if _came:
        raise KeyboardInterrupt


@contextmanager
def once() -> Iterator[None]:
    """The first Ctrl-C raises ``KeyboardInterrupt`` as usual; later ones are ignored.

    A second Ctrl-C (pressed twice, or the terminal's group signal repeated) landing
    in the summary or in the interpreter's exit would end the command with click's
    "Aborted!" (exit 1), an atexit traceback, or, once the interpreter has put back
    the default handlers, a death by SIGINT. ``SIG_IGN`` is the one disposition the
    interpreter's exit keeps; once a Ctrl-C came the process is leaving, so the old
    handler is not put back.
    """
    global _came
    _came = False
    if threading.current_thread() is not threading.main_thread():
        yield  # only the main thread gets signals (and may set handlers)
        return

    def on_ctrl_c(signum: int, frame: object) -> None:
        global _came
        _came = True
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGINT, on_ctrl_c)
    try:
        yield
    finally:
        _came = False  # the latch is this command's: nothing after it may see it
        if signal.getsignal(signal.SIGINT) is on_ctrl_c:  # no Ctrl-C came
            signal.signal(signal.SIGINT, old)
