"""``hil-bench validate``: check scenarios without running them."""

from __future__ import annotations

from pathlib import Path

import click

from hil_bench.cli.common import EXIT_INPUT, input_error, set_option
from hil_bench.scenario.schema import ScenarioError, load_scenario, scenario_paths


@click.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(path_type=Path))
@set_option("Override a key, validated like the file.")
def validate(files: tuple[Path, ...], overrides: tuple[str, ...]) -> None:
    """Validate scenario files (or folders of them); exit 2 if any is invalid.

    \b
    Example:
      hil-bench validate scenarios/ --set seed=3
    """
    bad = 0
    paths = scenario_paths(list(files))
    if not paths:
        raise input_error(
            "no scenario files in " + ", ".join(str(p) for p in files) + " (*.yaml, *.yml)"
        )
    for path in paths:
        try:
            sc = load_scenario(path, overrides)
        except ScenarioError as exc:
            bad += 1
            click.echo(str(exc), err=True)
            continue
        click.echo(f"ok  {path}  ({sc.name}: {sc.cycles} cycles, {sc.controller.kind}, {sc.mode})")
    if bad:
        raise SystemExit(EXIT_INPUT)
