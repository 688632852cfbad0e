"""A Ctrl-C whose ``KeyboardInterrupt`` is swallowed on its way up still stops a sweep.

Code that swallows exceptions while it runs (a Cython module's initialisation) loses
the interrupt raised in it; the handler's latch (``hil_bench.core.ctrl_c``) stops the
sweep at its next result instead of letting it run to the end and exit 0.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest

from hil_bench.core import ctrl_c
from hil_bench.experiments.sweep import JobSpec, execute, parse_grid, run_sweep

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "glass_plate_contact.yaml"
SHORT = ("duration_s=0.05", "expect={}")


@pytest.fixture
def sigint_kept() -> Iterator[None]:
    """The handler leaves SIGINT ignored once a Ctrl-C came (the command is leaving);
    pytest's process is not, so its own handler is put back."""
    old = signal.getsignal(signal.SIGINT)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def ctrl_c_swallowed() -> None:
    """A Ctrl-C that lands in code which swallows the exception it raises."""
    with contextlib.suppress(KeyboardInterrupt):
        signal.raise_signal(signal.SIGINT)


def specs(n: int) -> list[JobSpec]:
    text = PAPER.read_text(encoding="utf-8")
    return [JobSpec(i, text, str(PAPER), SHORT) for i in range(n)]


def test_a_lost_ctrl_c_stops_the_runs_at_the_next_result(sigint_kept):
    taken: list[int] = []
    with ctrl_c.once():
        ctrl_c_swallowed()
        assert ctrl_c.came()
        with pytest.raises(KeyboardInterrupt):
            execute(specs(3), workers=1, on_result=lambda rec: taken.append(rec["index"]))
    assert taken == [0]  # the run that finished is kept, and no other is started
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN  # later Ctrl-Cs stay ignored


def test_a_sweep_after_a_lost_ctrl_c_is_interrupted(sigint_kept, tmp_path):
    with ctrl_c.once():
        ctrl_c_swallowed()
        result = run_sweep(
            PAPER,
            parse_grid(["plant.plate.stiffness_nmm_per_deg=500:5000:3"]),
            base_overrides=SHORT,
            out_dir=tmp_path,
            workers=1,
        )
    assert result.interrupted  # the command exits 130, not 0
    assert len(result.records) == 1  # the run that finished is kept


def test_the_latch_is_the_commands_own(sigint_kept):
    """Without a Ctrl-C nothing stops, and a latch never outlives its ``once``."""
    with ctrl_c.once():
        assert not ctrl_c.came()
        ctrl_c.stop_if_came()
    with ctrl_c.once():
        ctrl_c_swallowed()
    assert not ctrl_c.came()
    assert len(execute(specs(2), workers=1)) == 2
