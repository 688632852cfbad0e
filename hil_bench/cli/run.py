"""``hil-bench run``: run scenarios, print verdicts, write reports and recordings."""

from __future__ import annotations

import datetime as _dt
import os
import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from hil_bench.bus.isolation import ENV_FLAG, IsolationError, run_isolated
from hil_bench.cli.common import (
    EXIT_FAIL,
    EXIT_INPUT,
    BoundedFloat,
    bus_options,
    bus_spec,
    input_error,
    load_all,
    out_dir_ok,
    out_file_ok,
    path_option,
    scenario_options,
    scenario_overrides,
    viewer_url_ok,
)
from hil_bench.cli.hints import setup_hint
from hil_bench.core.declared import MAX_RUN_S
from hil_bench.output.eta import Eta
from hil_bench.output.paths import make_run_dir
from hil_bench.output.report import Report, junit_xml, summary, write_json
from hil_bench.output.trace import headless
from hil_bench.run.runner import RunOptions, SetupError, run_scenario
from hil_bench.scenario.schema import Scenario


def _progress(name: str, eta: Eta, done_before: int) -> Any:
    """A live line on a terminal, else a line now and then; both with the job's ETA."""
    tty = sys.stderr.isatty()

    def show(k: int, n: int) -> None:
        done = done_before + k
        if tty:
            click.echo(
                f"\r  {name}: {100 * k // max(n, 1):3d} % ({k}/{n} cycles), {eta.text(done)}   ",
                nl=False,
                err=True,
            )
        elif (line := eta.update(done)) is not None:
            click.echo(f"  {name}: {k}/{n} cycles, {line}", err=True)

    return show


def _cycles(sc: Scenario, duration_s: float | None) -> int:
    """Cycles the run will have (the runner shortens the same way)."""
    if duration_s is None:
        return sc.cycles
    return min(sc.cycles, max(1, round(duration_s * 1e6 / sc.period_us)))


def recording_writer_ok(spawn: bool, connect: str | None) -> None:
    """``HIL_BENCH_RECORDING_WRITER`` is a writer this run can use, or exit 2 saying why."""
    from hil_bench.output.rrdcore import choice_problem

    problem = choice_problem(Path("trace.rrd"), spawn, connect)
    if problem is not None:
        raise input_error(problem)


def _phase_printer(name: str) -> Callable[[str], None]:
    def show(phase: str) -> None:
        click.echo(f"{name}: {phase}", err=True)

    return show


@click.command(
    epilog="""\b
Examples:
  hil-bench run scenarios/glass_plate_contact.yaml
  hil-bench run scenarios/glass_plate_contact.yaml --mode realtime --duration 1
  hil-bench run scenarios/realtime_contact.yaml --rt try     # SCHED_FIFO, if allowed
  hil-bench run scenarios/*.yaml --duration 0.5 --out /tmp/smoke --junit /tmp/smoke/junit.xml
  hil-bench run scenarios/glass_plate_contact.yaml --set controller.gains.kp_nmm_per_deg=120
  hil-bench run scenarios/glass_plate_contact.yaml --spawn        # open the Rerun viewer
"""
)
@click.argument("files", nargs=-1, required=True, type=click.Path(path_type=Path))
@scenario_options
@bus_options
@click.option(
    "--emulator",
    type=click.Choice(["thread", "process", "none"]),
    default="thread",
    show_default=True,
    help="Where the firmware runs: in-process, child process, or a real hand on the bus.",
)
@click.option(
    "--hardware",
    is_flag=True,
    help="Confirm that --emulator none drives a real hand (motors will move).",
)
@click.option(
    "--isolate",
    is_flag=True,
    help="Run the whole bench inside a private network namespace (for udp_multicast).",
)
@click.option(
    "--traffic-log",
    "traffic_log",
    type=click.Choice(["log", "asc", "blf", "none"]),
    default="log",
    show_default=True,
    help="Format of the raw CAN traffic log written next to the recording.",
)
@path_option("--out", "out_dir", "One folder per scenario run goes here.", Path("runs"))
@click.option(
    "--duration",
    type=BoundedFloat(min=0, min_open=True, max=MAX_RUN_S),
    default=None,
    help="Shorten each run to this many seconds (smoke tests; checks are not judged).",
)
@click.option("--spawn", is_flag=True, help="Open the Rerun viewer and stream to it.")
@click.option(
    "--connect",
    metavar="URL",
    default=None,
    help="Stream to a running Rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy.",
)
@path_option("--junit", "junit_file", "Also write a JUnit XML report.")
@click.option(
    "--rt",
    type=click.Choice(["off", "try", "require"]),
    default=None,
    help="Real-time mode: SCHED_FIFO, mlockall, a CPU for the loop (host.realtime). 'try' says "
    "what the OS refused and goes on; 'require' exits 2. Default: the scenario's, else off.",
)
@click.option("-q", "--quiet", is_flag=True, help="Only the verdict lines.")
def run(
    files: tuple[Path, ...],
    mode: str | None,
    interface: str | None,
    channel: str | None,
    bitrate: int | None,
    bus_args: tuple[str, ...],
    bus_from_config: bool,
    emulator: str,
    out_dir: Path,
    seed: int | None,
    overrides: tuple[str, ...],
    duration: float | None,
    spawn: bool,
    connect: str | None,
    junit_file: Path | None,
    quiet: bool,
    hardware: bool,
    isolate: bool,
    traffic_log: str,
    rt: str | None,
) -> None:
    """Run scenario FILES and judge them by their expectations.

    With no bus options the firmware emulator runs in this process on python-can's
    'virtual' bus. Exit code 0 when every check passes, 1 when one fails or a run
    aborts, 2 for bad input or set-up, 130/143/129 when stopped by SIGINT/SIGTERM/SIGHUP
    (motors disabled, report and recording kept).
    """
    if isolate and os.environ.get(ENV_FLAG) != "1":
        argv = [sys.executable, "-m", "hil_bench", *[a for a in sys.argv[1:] if a != "--isolate"]]
        try:
            raise SystemExit(run_isolated(argv))
        except IsolationError as exc:
            click.echo(f"--isolate: {exc}", err=True)
            raise SystemExit(EXIT_INPUT) from None
    recording_writer_ok(spawn, connect)
    extra = scenario_overrides(overrides, mode, seed)
    scenarios = load_all(files, extra)
    out_dir_ok(out_dir, "--out")
    if junit_file is not None:
        out_file_ok(junit_file, "--junit")
    viewer_url_ok(connect)
    if spawn and headless():
        click.echo(
            "--spawn: no display (neither DISPLAY nor WAYLAND_DISPLAY is set): not starting "
            "the Rerun viewer; the recording is still written (open it with `rerun FILE`)",
            err=True,
        )
        spawn = False
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    results: list[tuple[Report, Path | None]] = []
    started: list[_dt.datetime] = []
    interrupted: int | None = None
    write_failed = False
    cycles = [_cycles(sc, duration) for _, sc in scenarios]
    eta = Eta(sum(cycles), interval_s=10.0)
    for i, (path, sc) in enumerate(scenarios):
        spec = bus_spec(interface, channel, bitrate, bus_args, bus_from_config, sc)
        try:
            run_dir = make_run_dir(out_dir, f"{stamp}-{sc.name}")
        except OSError as exc:
            raise input_error(f"--out: cannot create a run folder in {out_dir}: {exc}") from None
        opts = RunOptions(
            out_dir=run_dir,
            emulator=emulator,  # type: ignore[arg-type]
            bus=spec,
            duration_s=duration,
            spawn=spawn,
            connect=connect,
            progress=None if quiet else _progress(sc.name, eta, sum(cycles[:i])),
            hardware=hardware,
            canlog=None if traffic_log == "none" else f".{traffic_log}",
            on_phase=None if quiet else _phase_printer(sc.name),
            rt=rt,  # type: ignore[arg-type]
        )
        started.append(_dt.datetime.now(_dt.UTC))
        try:
            result = run_scenario(sc, opts)
        except SetupError as exc:
            shutil.rmtree(run_dir, ignore_errors=True)  # nothing ran: leave no half a run folder
            raise input_error(f"{path}: cannot run: {setup_hint(spec, str(exc))}") from None
        if opts.progress is not None and sys.stderr.isatty():
            click.echo("\r" + " " * 79 + "\r", nl=False, err=True)
        report = result.report
        results.append((report, run_dir))
        if quiet:
            click.echo(f"{report.verdict:<8} {sc.name}  {run_dir}")
            if report.abort_reason:  # -q hides the table, never the reason
                click.echo(f"  aborted: {report.abort_reason}")
        else:
            click.echo(summary(report, run_dir))
        interrupted = result.stop.exit_code
        if interrupted is not None:
            break
    if len(results) > 1 or junit_file:
        overall = {
            "passed": all(r.passed for r, _ in results),
            "runs": [
                {
                    "scenario": r.scenario,
                    "verdict": r.verdict,
                    "passed": r.passed,
                    "dir": str(d),
                }
                for r, d in results
            ],
        }
        try:
            write_json(out_dir / f"{stamp}-summary.json", overall)
        except OSError as exc:
            click.echo(f"{stamp}-summary.json: NOT WRITTEN: {exc.strerror or exc}", err=True)
            write_failed = True
        if len(results) > 1:
            click.echo(
                f"\n{sum(r.passed for r, _ in results)} of {len(results)} scenarios "
                f"passed  ({out_dir / f'{stamp}-summary.json'})"
            )
    if junit_file:
        try:
            junit_file.parent.mkdir(parents=True, exist_ok=True)
            junit_file.write_bytes(junit_xml(results, started=started))
        except OSError as exc:
            click.echo(f"--junit {junit_file}: NOT WRITTEN: {exc.strerror or exc}", err=True)
            write_failed = True
    if interrupted is not None:
        raise SystemExit(interrupted)
    if write_failed:  # the evidence is incomplete, whatever the runs said
        raise SystemExit(EXIT_FAIL)
    if not all(r.passed for r, _ in results):
        raise SystemExit(EXIT_FAIL)
