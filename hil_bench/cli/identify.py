"""``hil-bench identify``: fit the emulator's plant to recorded traffic logs."""

from __future__ import annotations

from pathlib import Path

import click

from hil_bench.bus.logdata import LogDataError, read_cycles
from hil_bench.cli.common import EXIT_INPUT, load_all


@click.command(
    epilog="""\b
Example (record on the real hand, then identify):
  hil-bench run scenarios/identification_*.yaml --emulator none --hardware \\
      --interface socketcan --channel can0 --mode realtime --out runs/hand
  hil-bench identify runs/hand/*/traffic.log --out plant.yaml
  hil-bench twin runs/hand/*glass_plate*/traffic.log \\
      --scenario scenarios/glass_plate_contact.yaml --plant plant.yaml
"""
)
@click.argument("logs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option(
    "--scenario",
    "scenario_file",
    type=click.Path(path_type=Path),
    help="A scenario whose plant: section is the starting point (its defaults stay for every "
    "parameter the logs cannot give). Without it: the emulator's defaults.",
)
@click.option(
    "--out",
    "out_path",
    type=click.Path(path_type=Path),
    default=Path("plant.yaml"),
    show_default=True,
    help="The plant YAML to write; identify.json, identify.md and identify.png go beside it.",
)
@click.option(
    "--allow-partial",
    is_flag=True,
    help="Write the plant file and exit 0 even when the logs miss parameters they should give "
    "(those identified only where the bus shows them never fail the command).",
)
def identify(
    logs: tuple[Path, ...], scenario_file: Path | None, out_path: Path, allow_partial: bool
) -> None:
    """Estimate plant parameters, each with its 95 % interval, from traffic LOGS.

    LOGS are candump .log, .asc or .blf files written by runs of this bench (on the real hand:
    --emulator none --hardware). The scenarios/identification_*.yaml runs excite every
    parameter. A parameter the logs cannot pin down is named with the reason; unless
    --allow-partial is given that is exit 2 and no plant file is written. The transmission
    and plate stiffnesses, the plate's damping and the Stribeck velocities are identified
    only where the bus shows them; otherwise they keep their defaults and do not fail it.
    """
    from firmware_emulator.params import PlantParams
    from hil_bench.experiments.identify import IdentifyError
    from hil_bench.experiments.identify import identify as run_identify
    from hil_bench.experiments.identify_files import (
        fit_figure,
        identify_json,
        identify_md,
        plant_yaml,
        write_json,
    )

    if out_path.is_dir():
        click.echo(f"--out {out_path}: is a folder; give the plant YAML file to write", err=True)
        raise SystemExit(EXIT_INPUT)
    if not out_path.parent.exists():
        click.echo(f"--out {out_path}: folder {out_path.parent} does not exist", err=True)
        raise SystemExit(EXIT_INPUT)
    defaults = PlantParams()
    if scenario_file is not None:
        ((_, sc),) = load_all((scenario_file,), ())
        defaults = sc.plant
    try:
        data = read_cycles(list(logs))
        ident = run_identify(data, defaults)
    except (LogDataError, IdentifyError) as exc:
        click.echo(f"cannot identify: {exc}", err=True)
        raise SystemExit(EXIT_INPUT) from None
    width = max(len(e.key) for e in ident.estimates)
    for e in ident.identified():
        click.echo(
            f"  {e.key:<{width}}  {e.value:>10.5g}  [{e.ci_low:.5g} .. {e.ci_high:.5g}] {e.unit}"
        )
    for e in ident.not_identified():
        click.echo(f"  {e.key:<{width}}  not identified: {e.why}")
    for note in ident.notes:
        click.echo(f"  {note}")
    stem = out_path.parent / "identify"
    sources = [str(p) for p in logs]
    write_json(stem.with_suffix(".json"), identify_json(ident, sources, data.cycles))
    fit_figure(ident, stem.with_suffix(".png"))
    stem.with_suffix(".md").write_text(identify_md(ident, sources, data.cycles, "identify.png"))
    missing = ident.missing()
    if missing and not allow_partial:
        click.echo(
            f"cannot identify {len(missing)} parameter(s) from these logs (listed above); "
            f"no plant file written; see {stem.with_suffix('.md')} (or pass --allow-partial)",
            err=True,
        )
        raise SystemExit(EXIT_INPUT)
    header = "Identified by hil-bench identify from " + ", ".join(sources)
    out_path.write_text(plant_yaml(ident, header))
    click.echo(f"wrote {out_path}, {stem.with_suffix('.json')}, {stem.with_suffix('.md')}")
