"""``hil-bench soak``: repeat one scenario back to back and watch memory and file handles."""

from __future__ import annotations

import signal
import threading
from pathlib import Path
from types import FrameType

import click

from hil_bench.cli.common import (
    EXIT_FAIL,
    EXIT_INPUT,
    EXIT_INTERRUPTED,
    BoundedFloat,
    in_file_ok,
    load_all,
    out_file_ok,
    path_option,
    scenario_options,
    scenario_overrides,
)
from hil_bench.experiments.soak import DEFAULT_MAX_RSS_GROWTH_MB, Sample
from hil_bench.experiments.soak import soak as run_soak
from hil_bench.output.eta import format_duration
from hil_bench.output.report import write_json

#: A week: longer than any soak worth waiting for.
MAX_SOAK_MIN = 7 * 24 * 60.0
#: A million back-to-back runs.
MAX_SOAK_RUNS = 1_000_000
#: 64 GB: more growth than any machine has memory.
MAX_RSS_GROWTH_MB = 65_536.0


def soak_remaining_s(t_s: float, run: int, budget_s: float | None, runs: int | None) -> float:
    """Time left: the rest of the wall-time budget, or the remaining runs at the mean rate."""
    if budget_s is not None:
        return max(budget_s - t_s, 0.0)
    return t_s / max(run, 1) * max((runs or 0) - run, 0)


#: Ctrl-C, a service manager's stop and a closed terminal: finish reporting, exit 128 + N.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@click.command(
    epilog="""\b
Examples:
  hil-bench soak scenarios/glass_plate_contact.yaml --minutes 10
  hil-bench soak scenarios/glass_plate_contact.yaml --runs 20 --json /tmp/soak.json
  hil-bench soak scenarios/fault_bus_flood.yaml --minutes 1 --mode realtime
"""
)
@click.argument("file", type=click.Path(path_type=Path))
@click.option(
    "--minutes",
    type=BoundedFloat(min=0, min_open=True, max=MAX_SOAK_MIN),
    default=None,
    help="Wall time to keep going (at most a week).",
)
@click.option(
    "--runs", type=click.IntRange(1, MAX_SOAK_RUNS), default=None, help="Or a number of runs."
)
@scenario_options
@click.option(
    "--max-rss-growth-mb",
    type=BoundedFloat(min=0, max=MAX_RSS_GROWTH_MB),
    default=DEFAULT_MAX_RSS_GROWTH_MB,
    show_default=True,
    help="Allowed RSS growth after warm-up (median of last vs first quarter).",
)
@path_option("--json", "json_file", "Write every sample and the verdict here.")
@click.option(
    "--every",
    type=click.IntRange(0, MAX_SOAK_RUNS),
    default=0,
    help="Print every Nth sample (0: about 20 lines).",
)
def soak(
    file: Path,
    minutes: float | None,
    runs: int | None,
    mode: str | None,
    seed: int | None,
    overrides: tuple[str, ...],
    max_rss_growth_mb: float,
    json_file: Path | None,
    every: int,
) -> None:
    """Run scenario FILE back to back for --minutes (or --runs) and report RSS, file
    descriptors and threads over time, lost frames and failed runs.

    Exit 0 when every run passed, no frame was lost (scenarios without faults) and
    nothing grew beyond its bound; 1 otherwise; 2 for bad input; 130 on Ctrl-C,
    143 on SIGTERM, 129 on SIGHUP (the samples so far are reported, never as a pass).
    """
    if (minutes is None) == (runs is None):
        raise click.UsageError("give exactly one of --minutes or --runs")
    if (minutes is not None and minutes <= 0) or (runs is not None and runs < 1):
        raise click.UsageError("--minutes must be > 0 and --runs >= 1")
    extra = scenario_overrides(overrides, mode, seed)
    in_file_ok(file, "FILE")
    ((_, sc),) = load_all((file,), extra)
    if json_file is not None:
        out_file_ok(json_file, "--json")
    stop = threading.Event()
    budget = minutes * 60 if minutes is not None else None
    step = every if every > 0 else (max(1, runs // 20) if runs else 0)

    def show(s: Sample) -> None:
        nonlocal step
        if step == 0:  # --minutes: about 20 lines, judged from the first run's duration
            step = max(1, round((budget or 0.0) / max(s.t_s, 1e-3) / 20))
        if s.run == 1 or s.run % step == 0:
            click.echo(
                f"  run {s.run:5d}  t {s.t_s:8.1f} s  RSS {s.rss_mb:8.2f} MB  "
                f"fds {s.fds:4d}  threads {s.threads:3d}  "
                f"{'pass' if s.passed else 'FAIL'}  missing {s.missing} rejected {s.rejected}"
                f"  ETA {format_duration(soak_remaining_s(s.t_s, s.run, budget, runs))}"
            )

    stopped_by: list[int] = []

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stopped_by.append(signum)
        stop.set()

    old = {sig: signal.signal(sig, on_signal) for sig in STOP_SIGNALS}
    try:
        click.echo(
            f"soak {sc.name} ({sc.mode}): "
            + (f"{minutes:g} min" if minutes is not None else f"{runs} runs")
        )
        result = run_soak(
            sc,
            seconds=budget,
            runs=runs,
            max_rss_growth_mb=max_rss_growth_mb,
            stop=stop,
            on_sample=show,
        )
    except ValueError as exc:
        click.echo(str(exc), err=True)
        raise SystemExit(EXIT_INPUT) from None
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    for c in result.checks:
        mark = "PASS" if c["passed"] else "FAIL"
        click.echo(f"{mark:<5} {c['name']:<20} {c['value']!s:>10}  (limit {c['limit']})")
    word = "INTERRUPTED" if result.interrupted else "PASS" if result.passed else "FAIL"
    click.echo(
        f"{word}  {result.runs} runs, {result.cycles} cycles, "
        f"{result.frames_sent} commands in {result.wall_s:.1f} s"
    )
    if json_file is not None:
        try:
            write_json(json_file, result.as_dict())
        except OSError as exc:
            click.echo(f"--json {json_file}: NOT WRITTEN: {exc.strerror or exc}", err=True)
            raise SystemExit(EXIT_INTERRUPTED if result.interrupted else EXIT_FAIL) from None
    if result.interrupted:
        raise SystemExit(128 + stopped_by[0] if stopped_by else EXIT_INTERRUPTED)
    if not result.passed:
        raise SystemExit(EXIT_FAIL)
