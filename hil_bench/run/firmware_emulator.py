"""``firmware-emulator``: the finger DSP as a standalone process on a CAN bus.

The emulator itself (``firmware_emulator``) knows only the contract: the
clock, the codec and a ``can.BusABC``. Opening the bus (interface, channel,
isolation checks) is the bench's ``hil_bench.bus.open``, so this process shell
lives in the bench's ``run`` layer, beside ``peer.ProcessEmulator`` that starts
it, and the emulator package stays free of the bench, like firmware on the far
side of a real bus. (Not in ``cli``: that package imports every command, which
would add half a second to the child's start-up.)

In both time modes the DSP's timers (boot, heartbeat, watchdog) run on this
process's monotonic clock, as a real DSP's do; in lock-step the plant advances
exactly one control period per valid command, in real time it is integrated
against the clock. In lock-step, while ENABLED, the DSP's clock advances one
period per command frame instead: it follows the host's simulated time
(``firmware_emulator.lockstep`` says why).
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
from pathlib import Path
from types import FrameType

import can
import click
from pydantic import ValidationError

from firmware_emulator.dsp import Dsp, DspConfig
from firmware_emulator.lockstep import CommandClock, LockstepNode
from firmware_emulator.node import EmulatorNode
from firmware_emulator.params import (
    InitialParams,
    PlantParams,
    PlantParamsError,
    load_plant_params_file,
)
from hil_bench.bus.canerror import explain
from hil_bench.bus.isolation import shield_lifted
from hil_bench.bus.open import BusError, BusSpec, open_bus, parse_bus_arg
from hil_bench.core.clock import MonotonicClock

log = logging.getLogger("firmware_emulator")

#: Bad input or set-up, as for ``hil-bench`` (hil_bench.cli.common.EXIT_INPUT).
EXIT_INPUT = 2
#: CAN FD's data phase tops out at 8 Mbit/s; a larger bit rate is a typo.
MAX_BITRATE = 10_000_000
#: Declared field -> the option that sets it, for messages.
_OPTION_OF = {
    "watchdog_ms": "--watchdog-ms",
    "period_us": "--period-us",
    "abduction_deg": "--initial",
    "flexion_deg": "--initial",
}


@click.command(
    context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100},
    epilog="""Examples:

\b
  # on SocketCAN (vcan0 or a real adapter)
  firmware-emulator --interface socketcan --channel vcan0 --mode realtime
\b
  # on the isolated udp_multicast bus (inside `unshare -rn`, see README)
  firmware-emulator --interface udp_multicast --mode realtime --plant my_plant.yaml
""",
)
@click.option("--interface", default="virtual", show_default=True, help="python-can interface.")
@click.option("--channel", default="hil-bench", show_default=True, help="python-can channel.")
@click.option(
    "--bitrate",
    type=click.IntRange(1, MAX_BITRATE),
    default=None,
    help="Bit rate, for interfaces that set one.",
)
@click.option(
    "--bus-arg",
    "bus_args",
    multiple=True,
    metavar="KEY=VALUE",
    help="Extra interface option, repeatable.",
)
@click.option(
    "--bus-from-config",
    is_flag=True,
    help="Let python-can's config files / CAN_* variables fill in the bus.",
)
@click.option(
    "--plant",
    "plant_file",
    type=click.Path(path_type=Path),
    default=None,
    help="YAML file of plant parameters (see firmware_emulator/params.py).",
)
@click.option(
    "--mode",
    type=click.Choice(["lockstep", "realtime"]),
    default="realtime",
    show_default=True,
    help="Plant time: one period per command, or the wall clock.",
)
@click.option(
    "--seed",
    type=click.IntRange(0, 2**32 - 1),
    default=0,
    show_default=True,
    help="Sensor noise seed.",
)
@click.option("--watchdog-ms", type=float, default=None, help="Command watchdog (default 10 ms).")
@click.option(
    "--period-us",
    type=int,
    default=1000,
    show_default=True,
    help="Plant time per command in lock-step.",
)
@click.option(
    "--initial",
    nargs=2,
    type=float,
    default=(0.0, 0.0),
    show_default=True,
    metavar="ABD FLEX",
    help="Initial joint angles in degrees.",
)
@click.option(
    "--log-level",
    default="INFO",
    show_default=True,
    type=click.Choice(["DEBUG", "INFO", "WARNING", "ERROR"]),
)
def main(
    interface: str,
    channel: str,
    bitrate: int | None,
    bus_args: tuple[str, ...],
    bus_from_config: bool,
    plant_file: Path | None,
    mode: str,
    seed: int,
    watchdog_ms: float | None,
    period_us: int,
    initial: tuple[float, float],
    log_level: str,
) -> None:
    """Emulate the finger's DSP: answer actuator commands with encoder and torque frames."""
    logging.basicConfig(
        level=log_level, format="%(asctime)s firmware-emulator %(message)s", stream=sys.stderr
    )
    try:
        params = load_plant_params_file(plant_file) if plant_file else PlantParams()
        cfg_kwargs: dict[str, float] = {"period_us": period_us}
        if watchdog_ms is not None:
            cfg_kwargs["watchdog_ms"] = watchdog_ms
        config = DspConfig(**cfg_kwargs)
        InitialParams(abduction_deg=initial[0], flexion_deg=initial[1])  # the plant's bounds
        spec = BusSpec(
            interface,
            channel,
            bitrate,
            dict(parse_bus_arg(a) for a in bus_args),
            from_config=bus_from_config,
        )
        bus = open_bus(spec)
    except (PlantParamsError, BusError) as exc:
        click.echo(f"firmware-emulator: {exc}", err=True)
        raise SystemExit(EXIT_INPUT) from None
    except ValidationError as exc:  # an option outside its declared bounds
        for err in exc.errors():
            field = str(err["loc"][0]) if err["loc"] else ""
            option = _OPTION_OF.get(field, field)
            click.echo(f"firmware-emulator: {option}: {field}: {err['msg']}", err=True)
        raise SystemExit(EXIT_INPUT) from None
    except (ValueError, OSError) as exc:
        click.echo(f"firmware-emulator: bad configuration: {exc}", err=True)
        raise SystemExit(EXIT_INPUT) from None

    stop = threading.Event()

    def _stop(signum: int, _frame: FrameType | None) -> None:
        log.info("signal %s: stopping", signal.Signals(signum).name)
        stop.set()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    shield_lifted()  # started with SIGINT blocked: one that came meanwhile stops us now
    wall = MonotonicClock(spin_ns=0)
    clock = CommandClock(wall, period_us * 1000) if mode == "lockstep" else wall
    dsp = Dsp(
        params,
        config,
        seed=seed,
        mode="lockstep" if mode == "lockstep" else "realtime",
        now_ns=clock.now_ns(),
        initial_joint_deg=initial,
    )
    node = (
        LockstepNode(bus, dsp, clock)
        if isinstance(clock, CommandClock)
        else EmulatorNode(bus, dsp, clock)
    )
    log.info("on %s, mode %s, watchdog %.1f ms", spec.describe(), mode, config.watchdog_ms)
    if isinstance(node, LockstepNode):
        log.info(
            "lock-step: while ENABLED the DSP's clock advances %d us per command frame "
            "(the host's simulated time); the watchdog counts that time",
            period_us,
        )
    failed = False
    try:
        node.run(stop)
        if dsp.enabled:
            # Stopped while the motors were on (the host died or was killed): keep
            # running, as a real DSP would, until the watchdog has taken them off.
            log.info("stop requested while ENABLED: running until the command watchdog trips")
            if isinstance(node, LockstepNode):
                node.host_gone()  # no more simulated time: the watchdog runs on this clock
            node.run_until(
                lambda: not dsp.enabled, timeout_s=max(1.0, 5 * config.watchdog_ms / 1000)
            )
    except can.CanError as exc:  # the bus failed (interface down, adapter gone): say so, no trace
        failed = True
        log.error(
            "bus error on %s: %s; stopping (no torque once stopped)", spec.describe(), explain(exc)
        )
    finally:
        node._log_events()
        log.info(
            "stopped: %d frames in, %d out, %d rejected, state %s",
            node.frames_in,
            node.frames_out,
            dsp.counters.rejected,
            dsp.state.name,
        )
        bus.shutdown()
    if failed:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
