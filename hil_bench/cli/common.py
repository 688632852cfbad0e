"""Options and helpers shared by the commands."""

from __future__ import annotations

import contextlib
import importlib
import math
import urllib.parse
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import click
from pydantic import BaseModel

from hil_bench.bus.open import BusError, BusSpec, parse_bus_arg
from hil_bench.core import ctrl_c
from hil_bench.core.shipped import scenarios_dir
from hil_bench.output.paths import OutputPathError, check_dir, check_file
from hil_bench.scenario.schema import Scenario, ScenarioError, load_scenario, scenario_paths

F = TypeVar("F", bound=Callable[..., Any])

EXIT_FAIL = 1
EXIT_INPUT = 2
EXIT_INTERRUPTED = 130

#: Local worker processes: far more than any machine has cores (each is a whole bench).
MAX_WORKERS = 256
#: CAN FD's data phase tops out at 8 Mbit/s; a larger bit rate is a typo.
MAX_BITRATE = 10_000_000


class BoundedFloat(click.FloatRange):
    """A float option that is finite and within physical bounds (``FloatRange`` lets NaN by)."""

    name = "float"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        rv = click.FLOAT.convert(value, param, ctx)
        if not math.isfinite(rv):
            self.fail(f"{value!r} is not a finite number.", param, ctx)
        return super().convert(rv, param, ctx)


def declared_range(model: type[BaseModel], name: str) -> click.IntRange:
    """An int option with the bounds declared for ``model.name`` (declared once, not copied)."""
    bounds: dict[str, Any] = {}
    for meta in model.model_fields[name].metadata:
        for attr in ("ge", "le"):
            if getattr(meta, attr, None) is not None:
                bounds["min" if attr == "ge" else "max"] = getattr(meta, attr)
    return click.IntRange(**bounds)


def input_error(message: str) -> SystemExit:
    """Print one line on stderr; the caller raises the returned exit 2."""
    click.echo(message, err=True)
    return SystemExit(EXIT_INPUT)


def not_written(what: str | Path, exc: OSError) -> SystemExit:
    """An output that could not be written (disk full): say so; the caller raises exit 1."""
    click.echo(f"{what}: NOT WRITTEN: {exc.strerror or exc}", err=True)
    return SystemExit(EXIT_FAIL)


@contextlib.contextmanager
def ctrl_c_once() -> Iterator[None]:
    """``hil_bench.core.ctrl_c.once`` (the first Ctrl-C raises, later ones are ignored),
    with what a worker pool's start imports imported before the handler is in.

    numpy.random's Cython modules swallow an exception raised while they initialise;
    a Ctrl-C landing in that import (a sweep forking its pool) is otherwise caught only
    at the sweep's next result (``ctrl_c.stop_if_came``), a run later than it could be.
    """
    from hil_bench.experiments.pool import PRELOAD

    for name in PRELOAD:
        importlib.import_module(name)
    with ctrl_c.once():
        yield


def out_dir_ok(path: Path, option: str) -> None:
    """Exit 2 before any run when ``path`` cannot be an output folder."""
    try:
        check_dir(path)
    except OutputPathError as exc:
        raise input_error(f"{option}: {exc}") from None


def out_file_ok(path: Path, option: str) -> None:
    """Exit 2 before any run when ``path`` cannot be written as a file."""
    try:
        check_file(path)
    except OutputPathError as exc:
        raise input_error(f"{option}: {exc}") from None


def in_file_ok(path: Path, option: str) -> None:
    """Exit 2 when an input that must be one file is a folder or missing."""
    if path.is_dir():
        raise input_error(f"{option}: {path} is a folder; give one file")
    if not path.exists():
        raise input_error(f"{option}: {path}: no such file")


def viewer_url_ok(url: str | None) -> None:
    """``--connect``: a Rerun gRPC URL (rerun+http://HOST:PORT/proxy), checked before the run."""
    if url is None:
        return
    try:
        u = urllib.parse.urlsplit(url)
        port = u.port
    except ValueError as exc:
        raise input_error(f"--connect {url!r}: not a URL: {exc}") from None
    if u.scheme not in ("rerun", "rerun+http", "rerun+https") or not u.hostname or port is None:
        raise input_error(
            f"--connect {url!r}: expected a Rerun viewer URL like rerun+http://127.0.0.1:9876/proxy"
        )


def path_option(
    flag: str, dest: str, help: str, default: Path | None = None, **kwargs: Any
) -> Callable[[F], F]:
    """An option naming a file or folder (``Path``); a default is shown in the help."""
    kwargs.setdefault("type", click.Path(path_type=Path))
    return click.option(
        flag, dest, default=default, show_default=default is not None, help=help, **kwargs
    )


def set_option(help: str) -> Callable[[F], F]:
    """``--set KEY.PATH=VALUE``, repeatable: a scenario key overridden (validated like the file)."""
    return click.option("--set", "overrides", multiple=True, metavar="KEY.PATH=VALUE", help=help)


def bus_options(f: F) -> F:
    """python-can's own terms for choosing a bus."""
    for opt in reversed(
        [
            click.option(
                "--interface",
                default=None,
                help="python-can interface (default: in-process emulator on 'virtual').",
            ),
            click.option("--channel", default=None, help="python-can channel."),
            click.option(
                "--bitrate",
                type=click.IntRange(1, MAX_BITRATE),
                default=None,
                metavar="BIT/S",
                help="Bit rate in bit/s, e.g. 1000000 (the DBC's). Default: the interface's "
                "own setting; lock-step traffic logs are timed at the DBC's 1 Mbit/s.",
            ),
            click.option(
                "--bus-arg",
                "bus_args",
                multiple=True,
                metavar="KEY=VALUE",
                help="Extra interface option, repeatable.",
            ),
            click.option(
                "--bus-from-config",
                is_flag=True,
                help="Let python-can's config files / CAN_* variables supply the bus.",
            ),
        ]
    ):
        f = opt(f)
    return f


def scenario_options(f: F) -> F:
    """``--mode``, ``--seed`` and ``--set``: override scenario keys, validated like the file."""
    f = set_option("Override any scenario key (validated like the file). Repeatable.")(f)
    f = click.option(
        "--seed",
        type=click.IntRange(0, 2**32 - 1),
        default=None,
        help="Override the scenario's seed.",
    )(f)
    return click.option(
        "--mode",
        type=click.Choice(["lockstep", "realtime"]),
        default=None,
        help="Override the scenario's time mode.",
    )(f)


def scenario_overrides(
    overrides: tuple[str, ...], mode: str | None, seed: int | None
) -> tuple[str, ...]:
    """The ``--set`` overrides plus ``--mode`` and ``--seed`` as overrides of their own."""
    extra = list(overrides)
    if mode is not None:
        extra.append(f"mode={mode}")
    if seed is not None:
        extra.append(f"seed={seed}")
    return tuple(extra)


def execution_options(f: F) -> F:
    """Where the independent lock-step runs of ``compare`` and ``sweep`` execute."""
    f = click.option(
        "--dask",
        "dask_address",
        default=None,
        metavar="ADDRESS|local",
        help="Run on a Dask cluster (tcp://host:8786), or 'local' for a LocalCluster "
        "on 127.0.0.1. Needs the 'dask' extra.",
    )(f)
    return click.option(
        "--workers",
        type=click.IntRange(min=1, max=MAX_WORKERS),
        default=None,
        help="Local worker processes (default: the number of cores; 1 = serial).",
    )(f)


def bus_spec(
    interface: str | None,
    channel: str | None,
    bitrate: int | None,
    bus_args: tuple[str, ...],
    from_config: bool,
    scenario: Scenario | None = None,
) -> BusSpec | None:
    """The bus from the options, else the scenario's ``bus:``, else None (private virtual)."""
    try:
        args = dict(parse_bus_arg(a) for a in bus_args)
    except BusError as exc:
        raise click.UsageError(str(exc)) from None
    if interface or channel or from_config:
        return BusSpec(
            interface or ("" if from_config else "virtual"),
            channel or ("" if from_config else "hil-bench"),
            bitrate,
            args,
            from_config=from_config,
        )
    if scenario is not None and scenario.bus is not None:
        b = scenario.bus
        return BusSpec(
            b.interface, b.channel or "hil-bench", bitrate or b.bitrate, {**b.args, **args}
        )
    return None


def load_all(paths: tuple[Path, ...], overrides: tuple[str, ...]) -> list[tuple[Path, Scenario]]:
    """Load every scenario or exit 2 with every message."""
    files = scenario_paths(list(paths))
    if not files:
        raise input_error(
            "no scenario files in " + ", ".join(str(p) for p in paths) + " (*.yaml, *.yml)"
        )
    out, errors = [], []
    for p in files:
        try:
            out.append((p, load_scenario(p, overrides)))
        except ScenarioError as exc:
            errors.append(str(exc))
    if errors:
        click.echo("\n".join(errors), err=True)
        raise SystemExit(EXIT_INPUT)
    return out


def shipped_scenarios_dir() -> Path:
    """``./scenarios`` if there is one, else the shipped ones (in the wheel or the checkout)."""
    here = Path("scenarios")
    if here.is_dir():
        return here
    return scenarios_dir()
