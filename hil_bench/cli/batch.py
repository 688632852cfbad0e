"""The shell shared by ``compare`` and ``sweep``: their output folder and their exits."""

from __future__ import annotations

import contextlib
import datetime as _dt
from collections.abc import Iterator
from pathlib import Path

import click

from hil_bench.cli.common import EXIT_INPUT, EXIT_INTERRUPTED, input_error, not_written, out_dir_ok
from hil_bench.experiments.sweep import ExecutorError
from hil_bench.output.paths import make_run_dir
from hil_bench.scenario.schema import ScenarioError


def batch_out_dir(out_dir: Path | None, kind: str, scenario: Path, option: str = "--out") -> Path:
    """``out_dir`` checked (exit 2 if it cannot be one), else a new runs/<time>-KIND-<scenario>."""
    if out_dir is not None:
        out_dir_ok(out_dir, option)
        return out_dir
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    try:
        return make_run_dir(Path("runs"), f"{stamp}-{kind}-{scenario.stem}")
    except OSError as exc:
        raise input_error(f"cannot create a folder in runs/: {exc}") from None


@contextlib.contextmanager
def batch_exits(out_dir: Path, interrupted: str) -> Iterator[None]:
    """Bad input exits 2 (leaving no empty ``out_dir``), an unwritable output 1, and a
    Ctrl-C outside the runs (set-up, writing the summary) 130 after the line ``interrupted``."""
    try:
        yield
    except ScenarioError as exc:
        with contextlib.suppress(OSError):
            out_dir.rmdir()  # only if still empty: bad input leaves no folder behind
        raise input_error(str(exc)) from None
    except ExecutorError as exc:
        click.echo(str(exc), err=True)
        raise SystemExit(EXIT_INPUT) from None
    except OSError as exc:  # an output could not be written (disk full)
        raise not_written(exc.filename or out_dir, exc) from None
    except KeyboardInterrupt:
        click.echo(interrupted, err=True)
        raise SystemExit(EXIT_INTERRUPTED) from None
