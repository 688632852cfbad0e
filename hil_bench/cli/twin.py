"""``hil-bench twin``: the sim-vs-real diff of a recorded run."""

from __future__ import annotations

from pathlib import Path

import click

from hil_bench.bus.logdata import LogDataError, read_cycles
from hil_bench.cli.common import EXIT_INPUT, load_all


@click.command(
    epilog="""\b
Example:
  hil-bench twin runs/hand/20261215-120000-glass_plate_contact/traffic.log \\
      --scenario scenarios/glass_plate_contact.yaml --plant plant.yaml --out twin/
"""
)
@click.argument("log", type=click.Path(path_type=Path))
@click.option(
    "--scenario",
    "scenario_file",
    required=True,
    type=click.Path(path_type=Path),
    help="The scenario the log was recorded with (its plant: and dsp: sections).",
)
@click.option(
    "--plant",
    "plant_file",
    type=click.Path(path_type=Path),
    help="A plant YAML (e.g. from hil-bench identify) merged over the scenario's plant: section.",
)
@click.option(
    "--out",
    "out_dir",
    type=click.Path(path_type=Path),
    default=Path("twin"),
    show_default=True,
    help="Folder for twin.json, twin.md, twin.png and twin.rrd (created if missing).",
)
def twin(log: Path, scenario_file: Path, plant_file: Path | None, out_dir: Path) -> None:
    """Replay LOG's actuator commands open-loop into the emulator and compare its sensors.

    Prints NRMSE (the model's error, the recorded sensor noise taken out, by the run's range
    of that quantity) and maximum error per signal (joint angles from the encoders, joint
    torques); twin.rrd holds the recording under /recorded and the twin under /twin.
    """
    from firmware_emulator.params import PlantParamsError
    from hil_bench.experiments.identify_files import (
        twin_figure,
        twin_md,
        twin_recording,
        twin_signals,
        write_json,
    )
    from hil_bench.experiments.twin import (
        TwinError,
        compare,
        merge_plant,
        predict,
        read_plant_file,
        recorded_noise_sd_nmm,
    )

    if out_dir.exists() and not out_dir.is_dir():
        click.echo(f"--out {out_dir}: is a file, not a folder", err=True)
        raise SystemExit(EXIT_INPUT)
    ((_, sc),) = load_all((scenario_file,), ())
    plant = sc.plant
    if plant_file is not None:
        try:
            plant = merge_plant(plant, read_plant_file(plant_file))
        except PlantParamsError as exc:
            click.echo(f"--plant: {exc}", err=True)
            raise SystemExit(EXIT_INPUT) from None
    try:
        data = read_cycles([log], period_s=sc.period_us * 1e-6)
        pred = predict(data, plant, sc.dsp)
    except (LogDataError, TwinError) as exc:
        click.echo(f"cannot run the twin: {exc}", err=True)
        raise SystemExit(EXIT_INPUT) from None
    report = compare(data, pred, recorded_noise_sd_nmm(plant, data.period_s))
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / "twin.json", report.as_dict())
    (out_dir / "twin.md").write_text(twin_md(report))
    rec, sim = twin_signals(data.actuator_deg, data.joint_torque_nmm, pred)
    t = data.t_s - data.t_s[0]
    twin_figure(t, rec, sim, out_dir / "twin.png")
    twin_recording(t, rec, sim, out_dir / "twin.rrd")
    for name, s in report.signals.items():
        click.echo(
            f"  {name:<18} NRMSE {s.nrmse * 100:6.2f} %   max error {s.max_error:.4g} {s.unit}"
        )
    click.echo(f"wrote {out_dir}/twin.json, twin.md, twin.png, twin.rrd")
