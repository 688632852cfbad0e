"""``hil-bench replay``: judge a recorded traffic log offline, without a bus."""

from __future__ import annotations

import datetime as _dt
import shutil
from pathlib import Path

import click

from hil_bench.cli.common import (
    EXIT_FAIL,
    in_file_ok,
    input_error,
    load_all,
    out_dir_ok,
    path_option,
    set_option,
)
from hil_bench.output.paths import make_run_dir
from hil_bench.output.report import summary
from hil_bench.run.runner import RunOptions, SetupError, run_scenario


@click.command(
    epilog="""\b
Example:
  hil-bench replay runs/20261213-120000-glass_plate_contact/traffic.log \\
      --scenario scenarios/glass_plate_contact.yaml
"""
)
@click.argument("log", type=click.Path(path_type=Path))
@path_option(
    "--scenario",
    "scenario_file",
    "The scenario the log was recorded with (references, controller, expectations).",
    required=True,
)
@set_option("Override a scenario key.")
@path_option(
    "--out", "out_dir", "The replay's own folder (report.json, trace.rrd) goes here.", Path("runs")
)
def replay(log: Path, scenario_file: Path, overrides: tuple[str, ...], out_dir: Path) -> None:
    """Feed LOG (candump .log, .asc or .blf) through the decoder, controller and checks.

    Writes a new report.json and trace.rrd. The report's ``replay`` section compares the
    recomputed actuator commands with the recorded ones.
    """
    in_file_ok(log, "LOG")
    in_file_ok(scenario_file, "--scenario")
    ((_, sc),) = load_all((scenario_file,), (*overrides, "mode=lockstep"))
    out_dir_ok(out_dir, "--out")
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    try:
        run_dir = make_run_dir(out_dir, f"{stamp}-replay-{sc.name}")
    except OSError as exc:
        raise input_error(f"--out: cannot create a run folder in {out_dir}: {exc}") from None
    try:
        result = run_scenario(sc, RunOptions(out_dir=run_dir, replay=log, canlog=None))
    except SetupError as exc:
        shutil.rmtree(run_dir, ignore_errors=True)  # nothing ran: leave no half a run folder
        raise input_error(f"cannot replay: {exc}") from None
    click.echo(summary(result.report, run_dir))
    r = result.report.replay
    if r is not None:
        click.echo(
            f"  replay: {r.compared} commands compared, max difference {r.max_difference_nmm} N·mm"
        )
    if not result.passed:
        raise SystemExit(EXIT_FAIL)
