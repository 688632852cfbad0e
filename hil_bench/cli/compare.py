"""``hil-bench compare``: the paper's experiment, Controller 1 vs Controller 2, as one command."""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Any

import click

from hil_bench.cli.batch import batch_exits, batch_out_dir
from hil_bench.cli.common import (
    EXIT_FAIL,
    EXIT_INTERRUPTED,
    ctrl_c_once,
    execution_options,
    in_file_ok,
    path_option,
    set_option,
)
from hil_bench.experiments.compare import CONTROLLERS, console_text, run_compare
from hil_bench.output.eta import Eta
from hil_bench.output.trace import rrd_problem


def _progress(eta: Eta | None = None) -> Any:
    def show(done: int, total: int, rec: dict[str, Any]) -> None:
        nonlocal eta
        eta = eta or Eta(total)
        w = len(str(total))
        what = rec.get("error") or rec["verdict"]
        case = rec["values"].get("case")
        where = f" [{case}]" if case else ""
        left = eta.update(done)
        click.echo(
            f"[{done:>{w}}/{total}] {rec['label']}{where} seed {rec['values']['seed']} -> {what}"
            + (f"  ({left})" if left else ""),
            err=True,
        )

    return show


def _command(
    scenario: Path, seeds: int, overrides: tuple[str, ...], ablation: bool, robustness: bool
) -> str:
    parts = ["hil-bench", "compare", str(scenario)]
    if seeds != 1:
        parts += ["--seeds", str(seeds)]
    for o in overrides:
        parts += ["--set", o]
    if not ablation:
        parts.append("--no-ablation")
    if robustness:
        parts.append("--robustness")
    return shlex.join(parts)


@click.command(
    epilog="""\b
Examples:
  hil-bench compare scenarios/glass_plate_contact.yaml
  hil-bench compare scenarios/glass_plate_contact.yaml --seeds 5 --out runs/compare
  hil-bench compare scenarios/glass_plate_contact.yaml --set plant.plate.stiffness_nmm_per_deg=3000
  hil-bench compare scenarios/stiff_plate.yaml --no-ablation --workers 1
  hil-bench compare scenarios/glass_plate_contact.yaml --seeds 3 --no-ablation --robustness
"""
)
@click.argument("scenario", type=click.Path(path_type=Path))
@click.option(
    "--seeds",
    type=click.IntRange(min=1, max=1000),
    default=1,
    show_default=True,
    help="Repeat over this many seeds (scenario seed, +1, ...): mean ± std.",
)
@path_option(
    "--out",
    "out_dir",
    "Folder for compare.json, compare.md, compare.png and compare.rrd "
    "(default: runs/<time>-compare-<scenario>).",
)
@execution_options
@set_option("Override a scenario key for both controllers. Repeatable.")
@click.option(
    "--ablation/--no-ablation",
    default=True,
    show_default=True,
    help="Also run the ablation (Controller 1 + each ingredient alone, + all).",
)
@path_option(
    "--resume",
    "resume_dir",
    "Continue an interrupted comparison in DIR (same scenario and options): "
    "runs already in DIR/results.jsonl are not repeated.",
    type=click.Path(path_type=Path, file_okay=False),
    metavar="DIR",
)
@click.option(
    "--robustness",
    is_flag=True,
    help="Also run the robustness grid (plate stiffness 200-2000 N·mm/deg, each friction "
    "parameter ±30 %, sensor noise ×2; each over the same seeds) and count the cases in "
    "which Controller 2 stays better on all five metrics.",
)
@click.option("--strict", is_flag=True, help="Exit 1 when a claim of the paper is not reproduced.")
@click.option("-q", "--quiet", is_flag=True, help="No per-run progress lines.")
def compare(
    scenario: Path,
    seeds: int,
    out_dir: Path | None,
    workers: int | None,
    dask_address: str | None,
    overrides: tuple[str, ...],
    ablation: bool,
    robustness: bool,
    strict: bool,
    quiet: bool,
    resume_dir: Path | None,
) -> None:
    """Run Controller 1 (conventional) and Controller 2 (hybrid) on SCENARIO and
    compare them with the paper's table and claims.

    Both run in lock-step on the same plant and seed. The claims' tolerances are
    fixed in hil_bench.experiments.compare ('about 75 %' = 65-85 %, 'nearly 50 %' = 40-60 %).
    A claim the emulation does not reproduce is a finding, reported plainly; the
    exit code is 0 unless a run failed to complete (1) or --strict is given.
    """
    click.get_current_context().with_resource(ctrl_c_once())  # a 2nd Ctrl-C: still 130
    in_file_ok(scenario, "SCENARIO")
    if resume_dir is not None:
        if out_dir is not None and out_dir != resume_dir:
            raise click.UsageError("--resume DIR writes to DIR; leave out --out")
        if not resume_dir.is_dir():
            raise click.BadParameter(f"{resume_dir}: no such folder", param_hint="--resume")
        out_dir = resume_dir
    out_dir = batch_out_dir(
        out_dir, "compare", scenario, "--out" if resume_dir is None else "--resume"
    )
    with batch_exits(out_dir, "interrupted"):
        result = run_compare(
            scenario,
            seeds=seeds,
            base_overrides=overrides,
            ablation=ablation,
            robustness=robustness,
            out_dir=out_dir,
            workers=workers,
            dask=dask_address,
            command=_command(scenario, seeds, overrides, ablation, robustness),
            progress=None if quiet else _progress(),
            resume=resume_dir is not None,
        )
    doc = result.document
    rrd = rrd_problem(out_dir / "compare.rrd")
    if rrd is not None:
        click.echo(f"{out_dir / 'compare.rrd'}: NOT WRITTEN: {rrd}", err=True)
    if result.interrupted:
        again = _command(scenario, seeds, overrides, ablation, robustness) + f" --resume {out_dir}"
        click.echo(
            f"interrupted: {len(result.records)} of {doc['jobs']} runs finished; "
            f"{out_dir / 'compare.json'} and compare.md cover them. Continue with:\n  {again}",
            err=True,
        )
        raise SystemExit(EXIT_INTERRUPTED)
    click.echo(console_text(doc))
    click.echo("")
    for kind, path in result.outputs.items():
        click.echo(f"{kind}: {path}")
    broken = [
        r
        for r in result.records
        if r["label"] in CONTROLLERS and (r.get("error") or r.get("aborted"))
    ]
    for r in broken:
        click.echo(
            f"run {r['label']} seed {r['values']['seed']} did not complete: "
            f"{r.get('error') or r.get('abort_reason')}",
            err=True,
        )
    if broken or rrd is not None:
        raise SystemExit(EXIT_FAIL)
    if strict and not all(c["reproduced"] for c in doc["claims"]):
        raise SystemExit(EXIT_FAIL)
