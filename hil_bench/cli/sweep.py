"""``hil-bench sweep``: run a scenario over a grid of parameters and classify each run."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import click

from hil_bench.cli.batch import batch_exits, batch_out_dir
from hil_bench.cli.common import (
    EXIT_FAIL,
    EXIT_INPUT,
    EXIT_INTERRUPTED,
    BoundedFloat,
    ctrl_c_once,
    execution_options,
    in_file_ok,
    path_option,
    set_option,
)
from hil_bench.experiments.sweep import (
    DEFAULT_BAND_PCT,
    KE_KEY,
    KFI_KEY,
    MAP_FILE,
    RESULTS_FILE,
    SUMMARY_FILE,
    GridError,
    SweepResult,
    parse_grid,
    run_sweep,
)
from hil_bench.output.eta import Eta

_SHORT = {KE_KEY: "K_e", KFI_KEY: "K_fi"}
#: deg/(N·mm): the fitted τ is ~1e-3; at 1000 the bound 2/(K_e τ) is below any usable K_fi.
MAX_TAU = 1000.0


def _short(key: str) -> str:
    return _SHORT.get(key, key.rsplit(".", 1)[-1])


def _progress(quiet: bool) -> Any:
    if quiet:
        return None
    eta: Eta | None = None

    def show(done: int, total: int, rec: dict[str, Any]) -> None:
        nonlocal eta
        eta = eta or Eta(total)
        values = " ".join(f"{_short(k)}={v}" for k, v in rec["values"].items())
        st = rec.get("stability") or {}
        detail = ""
        if rec["verdict"] in ("stable", "oscillating") and st.get("p2p_nmm") is not None:
            detail = f" (p2p {st['p2p_nmm']:.1f} N·mm, {st['alternations']} swings)"
        elif rec["verdict"] == "fault":
            detail = f" ({', '.join(rec.get('faults') or [])})"
        elif rec.get("error"):
            detail = f" ({rec['error'].splitlines()[0]})"
        w = len(str(total))
        left = eta.update(done)
        if left:
            detail += f"  ({left})"
        click.echo(f"[{done:>{w}}/{total}] {values} -> {rec['verdict']}{detail}", err=True)

    return show


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.0f} %"


def stability_text(st: dict[str, Any]) -> str:
    lines = [f"Stability condition {st['bound']}:"]
    if st.get("tau") is not None:
        lines.append(f"  tau = {st['tau']:.4g} {st['tau_unit']}; {st['tau_source']}")
        lines.append(
            f"  prediction agrees with the verdict in {_pct(st['agreement'])} of "
            f"{st['cells_judged']} cells ({st['unstable_cells']} unstable; "
            f"{st['false_stable']} predicted stable but not, {st['false_unstable']} predicted "
            f"unstable but stable)"
        )
        if st.get("agreement_without_contact_lost") is not None:
            lines.append(
                f"  without the contact_lost cells: {_pct(st['agreement_without_contact_lost'])}"
            )
        ind = st.get("ke_independent") or {}
        lines.append(
            f"  for comparison: best K_e-independent limit on K_fi "
            f"{_pct(ind.get('agreement'))}, 'everything stable' "
            f"{_pct(st.get('baseline_all_stable'))}"
        )
        lines.append(
            f"  the paper's K_fi = 0.1 reaches the bound at K_e = "
            f"{st['ke_at_paper_kfi']:.4g} N·mm/deg"
        )
    if st.get("note"):
        lines.append(f"  {st['note']}")
    if st.get("per_ke"):
        lines.append("  per K_e: largest stable K_fi / smallest unstable K_fi / bound")
        for row in st["per_ke"]:

            def f(v: Any) -> str:
                return "–" if v is None else f"{v:.3g}"

            lines.append(
                f"    K_e {row['ke']:>8.4g}: {f(row['largest_stable_kfi']):>7} / "
                f"{f(row['smallest_unstable_kfi']):>7} / "
                f"{f(row['predicted_kfi_bound']):>7}"
            )
    return "\n".join(lines)


def summary_text(result: SweepResult, out_dir: Path | None) -> str:
    d = result.as_dict()
    lines = [
        f"{result.scenario}: {d['finished']} of {d['points']} runs"
        + (" (INTERRUPTED)" if result.interrupted else "")
        + (f", {result.reused} reused" if result.reused else "")
        + ": "
        + ", ".join(f"{n} {v}" for v, n in d["verdicts"].items())
    ]
    if result.stability is not None:
        lines.append(stability_text(result.stability))
    if out_dir is not None:
        lines.append(f"results: {out_dir / RESULTS_FILE}, {out_dir / SUMMARY_FILE}")
        png = out_dir / (MAP_FILE if result.stability is not None else "sweep.png")
        if png.exists():
            lines.append(f"figure: {png}")
    return "\n".join(lines)


@click.command(
    epilog="""\b
Grid forms (repeat --grid; the first varies slowest):
  KEY=START:STOP:N[:lin|log10]   N values, START and STOP included
  KEY=START:STOP:lin|log10       5 values
  KEY=A,B,C                      a list of YAML values
\b
Examples:
  hil-bench sweep scenarios/glass_plate_contact.yaml \\
      --grid plant.plate.stiffness_nmm_per_deg=100:20000:8:log10 \\
      --grid controller.gains.kfi_per_sample=0.01:1:8:log10
  hil-bench sweep scenarios/glass_plate_contact.yaml --set plant.plate.damping_nmm_s_per_deg=2 \\
      --grid plant.plate.stiffness_nmm_per_deg=100:20000:8:log10 \\
      --grid controller.gains.kfi_per_sample=0.01:1:8:log10 --workers 2 --out runs/map-d2
  hil-bench sweep scenarios/glass_plate_contact.yaml --grid controller.kind=hybrid,conventional \\
      --grid seed=1:5:5
  hil-bench sweep scenarios/stiff_plate.yaml --grid controller.gains.kfi_per_sample=0.05:1:6 \\
      --dask local
  hil-bench sweep ... --out runs/map --resume      # continue an interrupted sweep
"""
)
@click.argument("scenario", type=click.Path(path_type=Path))
@click.option(
    "--grid",
    "grids",
    multiple=True,
    required=True,
    metavar="KEY=START:STOP:N[:lin|log10]",
    help="A swept key and its values.",
)
@set_option("Override a scenario key for every run (validated like the file).")
@execution_options
@path_option(
    "--out",
    "out_dir",
    "Folder for results.jsonl, sweep.json and the figure (default: runs/<time>-sweep-<scenario>).",
)
@click.option(
    "--resume",
    is_flag=True,
    help="Reuse the finished runs in --out from an earlier, interrupted sweep.",
)
@click.option(
    "--tau",
    type=BoundedFloat(min=0, min_open=True, max=MAX_TAU),
    default=None,
    help="τ for the paper's bound K_fi < 2/(K_e τ), in deg/(N·mm) (default: fitted from the runs).",
)
@click.option(
    "--band-pct",
    type=BoundedFloat(min=0, min_open=True, max=100),
    default=DEFAULT_BAND_PCT,
    show_default=True,
    help="Oscillation threshold h as % of the torque target.",
)
@click.option("-q", "--quiet", is_flag=True, help="No per-run progress lines.")
def sweep(
    scenario: Path,
    grids: tuple[str, ...],
    overrides: tuple[str, ...],
    workers: int | None,
    dask_address: str | None,
    out_dir: Path | None,
    resume: bool,
    tau: float | None,
    band_pct: float,
    quiet: bool,
) -> None:
    """Run SCENARIO over a grid of parameters, in lock-step, and classify each run.

    Each run is 'stable', 'oscillating' (the torque error swings across ±band at least
    4 times in the last half of the contact phase, after removing its trend),
    'contact_lost', 'fault' (a DSP fault, e.g. over-torque), 'no_contact' or 'error'.
    Results are written as they finish, so an interrupted sweep (Ctrl-C, exit 130)
    keeps them. A K_e × K_fi grid also gets the stability map with the paper's bound.
    """
    click.get_current_context().with_resource(ctrl_c_once())  # a 2nd Ctrl-C: still 130
    try:
        axes = parse_grid(grids)
    except GridError as exc:
        click.echo(str(exc), err=True)
        raise SystemExit(EXIT_INPUT) from None
    in_file_ok(scenario, "SCENARIO")
    out_dir = batch_out_dir(out_dir, "sweep", scenario)
    # a Ctrl-C inside the runs ends the sweep with result.interrupted, not here
    with batch_exits(out_dir, f"interrupted; finished runs are in {out_dir / RESULTS_FILE}"):
        result = run_sweep(
            scenario,
            axes,
            base_overrides=overrides,
            out_dir=out_dir,
            workers=workers,
            dask=dask_address,
            resume=resume,
            tau=tau,
            band_pct=band_pct,
            progress=_progress(quiet),
        )
    click.echo(summary_text(result, out_dir))
    sys.stdout.flush()
    if result.interrupted:
        raise SystemExit(EXIT_INTERRUPTED)
    if any(r["verdict"] == "error" for r in result.records):
        raise SystemExit(EXIT_FAIL)
