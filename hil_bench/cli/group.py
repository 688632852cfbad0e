"""The ``hil-bench`` click group: commands imported on first use.

Apart from ``hil_bench.cli`` (the console script's entry), so that the entry forks the
recording's writer before click and the commands are imported (``cli.run_main``).
"""

from __future__ import annotations

import gc
import importlib

import click

from hil_bench import __version__
from hil_bench.cli import COMMANDS, POOL_COMMANDS, wants_pool


class LazyGroup(click.Group):
    """click's group with the commands imported on first use (click's documented pattern)."""

    invoked: str | None = None  # the command that ran, for ``entry``
    #: Set by ``run_main``: the cyclic collector is off until the command's module is imported.
    collector_paused = False

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted({*COMMANDS, *super().list_commands(ctx)})

    def resolve_command(
        self, ctx: click.Context, args: list[str]
    ) -> tuple[str | None, click.Command | None, list[str]]:
        if args and args[0] in POOL_COMMANDS and wants_pool(args[1:]):
            # the server imports the bench on the other core while this process
            # imports the command: a pool's start leaves the critical path
            from hil_bench.experiments.pool import start_server

            start_server()
        name, cmd, rest = super().resolve_command(ctx, args)
        LazyGroup.invoked = name
        return name, cmd, rest

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in COMMANDS:
            module, attr = COMMANDS[cmd_name]
            cmd = getattr(importlib.import_module(module), attr)
            if LazyGroup.collector_paused:
                resume_collector()
            assert isinstance(cmd, click.Command)
            return cmd
        return super().get_command(ctx, cmd_name)


@click.group(
    cls=LazyGroup,
    context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100},
)
@click.version_option(__version__, prog_name="hil-bench")
def main() -> None:
    """Hardware-in-the-loop bench over CAN for the HIT/DLR finger base joint.

    \b
    Examples:
      hil-bench run scenarios/glass_plate_contact.yaml
      hil-bench run scenarios/*.yaml --duration 0.5 --out /tmp/smoke
      hil-bench validate scenarios/
      hil-bench soak scenarios/glass_plate_contact.yaml --minutes 10
      hil-bench list
      hil-bench dbc
      hil-bench params controller.gains
      hil-bench interfaces
    """


def resume_collector() -> None:
    """Freeze what the start-up made, then turn the cyclic collector back on.

    Start-up makes ≈10^5 objects that live as long as the process (pydantic's schemas,
    numpy, python-can, the DBC) and ≈800 objects of cyclic garbage. Collections
    during the import, and the full ones the run triggers later, would only walk them
    again: off, then frozen, saves ≈1 % of the instructions of ``hil-bench run``'s own
    process and 2 % of its recording writer's (forked, it inherits the frozen objects).
    """
    LazyGroup.collector_paused = False
    gc.freeze()
    gc.enable()
