"""Opening a bus from configuration, in python-can's own terms.

The runner and the emulator only ever see ``can.BusABC``; which interface it is
comes from ``--interface/--channel/--bitrate/--bus-arg`` or a scenario's
``bus:`` section, never from ``if interface == ...`` branches elsewhere.

python-can's config files and ``CAN_*`` variables leak unrelated keys into
explicit ``can.Bus(...)`` calls, so they are ignored unless the user opts in.

``udp_multicast`` is refused outside a private network namespace: its traffic
must never leave this machine (docs/design.md §5). Whether any other bus may be driven is
judged on the opened object by ``hil_bench.bus.proof``.

On ``socketcan`` the bus gets kernel filters for the DBC's ids (``CAN_RAW_FILTER``)
unless ``can_filters`` is given: a flood of other ids never reaches user space, so
it costs the 1 kHz loop nothing. Error frames still arrive (``hil_bench.bus.canerror``).
"""

from __future__ import annotations

import importlib
import os
import queue
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
from can.bus import LOG as _RECV_LOG  # python-can's own log of every frame received
from can.interfaces.udp_multicast import UdpMulticastBus
from can.interfaces.virtual import VirtualBus, channels_lock

from hil_bench.bus.codec import contract
from hil_bench.bus.message import copy_message

#: The IPv4 multicast group the bench uses for udp_multicast (site-local scope).
UDP_MULTICAST_GROUP = "239.74.163.2"


class InProcessBus(VirtualBus):
    """python-can's ``virtual`` bus with a cheaper copy per receiver.

    ``VirtualBus.send`` deep-copies the message for every receiver, a large share of
    the lock-step loop; a copy of the same fields (``copy_message``) costs a fraction of
    that. Everything else, the channel registry included, is python-can's, so
    an ``InProcessBus`` and a plain ``virtual`` bus on one channel talk to each other.

    Its receive queue is a ``queue.SimpleQueue`` when unbounded (``rx_queue_size=0``,
    the default): the same ``put``/``get`` calls the virtual bus makes, in C, without
    ``queue.Queue``'s Python-level condition variables (and each empty poll raises
    ``queue.Empty`` either way). A poll (``recv(0.0)``) takes
    the frame from the ``SimpleQueue`` or returns at once when it is empty
    (``_recv_internal``, the hook python-can documents for an interface): every drain of
    the lock-step loop ends in an empty one, and raising and catching ``queue.Empty``
    cost it more than the check. A bus has one consumer, so a queue found not empty
    still holds the frame.
    """

    def __init__(self, channel: Any = "channel-0", rx_queue_size: int = 0, **kwargs: Any):
        super().__init__(channel=channel, rx_queue_size=rx_queue_size, **kwargs)
        self._fast: queue.SimpleQueue[can.Message] | None = None
        if rx_queue_size:
            return  # python-can's bounded queue: it drops the oldest frame when full
        fast: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
        with channels_lock:
            while True:  # a frame already sent to it stays (none, unless another thread sends)
                try:
                    fast.put(self.queue.get_nowait())
                except queue.Empty:
                    break
            self.channel[self.channel.index(self.queue)] = fast  # type: ignore[call-overload]
            self.queue = fast  # type: ignore[assignment]
        self._fast = fast

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """A poll without filters is one ``_recv_internal`` try, as in python-can's ``recv``,
        without its deadline loop (two ``time()`` calls a poll, five polls a lock-step cycle)."""
        if timeout == 0.0 and self._filters is None:
            msg, _ = self._recv_internal(0.0)
            if msg is not None:
                _RECV_LOG.log(self.RECV_LOGGING_LEVEL, "Received: %s", msg)
            return msg
        return super().recv(timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        fast = self._fast
        if timeout == 0.0 and fast is not None:  # a poll: the one consumer, no wait
            self._check_if_open()
            return (None if fast.empty() else fast.get_nowait()), False
        return super()._recv_internal(timeout)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        all_sent = True
        for bus_queue in self.channel:
            if bus_queue is self.queue and not self.receive_own_messages:
                continue
            copy = copy_message(
                msg, timestamp=timestamp, channel=self.channel_id, is_rx=bus_queue is not self.queue
            )
            try:
                bus_queue.put(copy, block=True, timeout=timeout)
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise can.CanOperationError("Could not send message to one or more recipients")


class BusError(Exception):
    """A bus that cannot be opened or used; the message names the bus."""


@dataclass(frozen=True)
class BusSpec:
    interface: str = "virtual"
    channel: str = "hil-bench"
    bitrate: int | None = None
    args: dict[str, Any] = field(default_factory=dict)
    from_config: bool = False

    @property
    def effective_channel(self) -> str:
        """The channel opened: udp_multicast without a group address uses the bench's group."""
        if self.interface == "udp_multicast" and not (self.channel and self.channel[0].isdigit()):
            return UDP_MULTICAST_GROUP
        return self.channel

    def resolved(self) -> tuple[str, str]:
        """Interface and channel as python-can will resolve them (config files, ``CAN_*``)."""
        if not self.from_config:
            return self.interface, self.effective_channel
        try:
            given = {"interface": self.interface, "channel": self.channel}
            given = {k: v for k, v in given.items() if v}
            cfg = can.util.load_config(config={**self.args, **given})
        except Exception:  # a config python-can rejects: say what it was given
            return (
                self.interface or os.environ.get("CAN_INTERFACE", "?"),
                self.channel or os.environ.get("CAN_CHANNEL", "?"),
            )
        return str(cfg.get("interface") or "?"), str(cfg.get("channel") or "?")

    def describe(self) -> str:
        interface, channel = self.resolved()
        extra = "".join(f" {k}={v}" for k, v in sorted(self.args.items()))
        rate = f" @ {self.bitrate} bit/s" if self.bitrate else ""
        source = " (from python-can config)" if self.from_config else ""
        return f"{interface}:{channel}{rate}{extra}{source}"


def parse_bus_arg(text: str) -> tuple[str, Any]:
    """``key=value`` with the value read as int, float, bool or string."""
    if "=" not in text:
        raise BusError(f"--bus-arg {text!r}: expected key=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key.isidentifier():
        raise BusError(f"--bus-arg {text!r}: {key!r} is not a valid option name")
    value: Any = raw
    low = raw.lower()
    if low in ("true", "false"):
        value = low == "true"
    else:
        for conv in (int, float):
            try:
                value = conv(raw)
                break
            except ValueError:
                pass
    return key, value


def network_interfaces() -> list[str]:
    """Interfaces of this process's network namespace (from /proc/self/net/dev)."""
    try:
        lines = Path("/proc/self/net/dev").read_text().splitlines()[2:]
    except OSError:
        return []
    return [line.split(":", 1)[0].strip() for line in lines if ":" in line]


def in_private_netns() -> bool:
    """True when loopback is the only interface: nothing here can reach another host."""
    names = network_interfaces()
    return bool(names) and all(name == "lo" for name in names)


def _refuse_multicast(spec: BusSpec) -> BusError:
    return BusError(
        f"bus {spec.describe()}: udp_multicast is only used inside a private network "
        "namespace (run with --isolate, or under `unshare -rn`); refusing to send "
        "multicast on a network with other interfaces "
        f"({', '.join(network_interfaces()) or 'unknown'})"
    )


def _multicasts(interface: str) -> bool:
    """Whether python-can's ``interface`` name is udp_multicast (or a class built on it)."""
    if interface == "udp_multicast":
        return True
    module_class = can.interfaces.BACKENDS.get(interface)
    if module_class is None:
        return False
    try:
        cls = getattr(importlib.import_module(module_class[0]), module_class[1])
    except Exception:  # python-can reports an unloadable interface when opening it
        return False
    return isinstance(cls, type) and issubclass(cls, UdpMulticastBus)


def contract_filters() -> list[dict[str, Any]]:
    """python-can filters passing exactly the DBC's (standard, 11-bit) ids."""
    ids = sorted(contract().ids)
    return [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids]


def open_bus(spec: BusSpec, *, receive_own_messages: bool = False) -> can.BusABC:
    """Open ``spec`` or raise ``BusError`` with a message naming the bus.

    udp_multicast is refused outside a private namespace before the socket joins its
    group (as python-can will resolve the interface, config files included) and again
    on the object opened, whatever asked for it.
    """
    kwargs: dict[str, Any] = dict(spec.args)
    interface, _ = spec.resolved()
    if _multicasts(interface) and not in_private_netns():
        raise _refuse_multicast(spec)
    if interface == "socketcan":
        kwargs.setdefault("can_filters", contract_filters())
    if spec.interface == "udp_multicast":
        channel = spec.effective_channel
        kwargs.setdefault("fd", False)
    else:
        channel = spec.channel
        if spec.interface == "virtual":
            kwargs.setdefault("receive_own_messages", receive_own_messages)
    if spec.bitrate is not None:
        kwargs.setdefault("bitrate", spec.bitrate)
    try:
        if spec.interface == "virtual" and not spec.from_config:
            bus: can.BusABC = InProcessBus(channel=channel, **kwargs)
        elif spec.from_config:
            bus = can.Bus(channel=channel or None, interface=spec.interface or None, **kwargs)
        else:
            bus = can.Bus(channel=channel, interface=spec.interface, ignore_config=True, **kwargs)
    except Exception as exc:  # python-can raises many types; the user needs one clear message
        raise BusError(f"cannot open bus {spec.describe()}: {type(exc).__name__}: {exc}") from exc
    if isinstance(bus, UdpMulticastBus) and not in_private_netns():
        bus.shutdown()
        raise _refuse_multicast(spec)
    return bus
