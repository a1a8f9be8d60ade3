"""The bus under the HIL nodes: python-can configuration, logging, and a `Port` per node.

Configuration is python-can's own (`can.util`): command-line arguments win,
then `CAN_INTERFACE` / `CAN_CHANNEL` / `CAN_CONFIG`, then the config files
(`~/can.conf`, `/etc/can.conf`, `~/.canrc`); with none of them the link is
socketcan on vcan0.

A `Port` sends and receives through one bus and writes every frame it puts on
or takes off the bus to a candump-format log (python-can's
`CanutilsLogWriter`, the writer `can.Logger` picks for `.log`; `T` marks
frames sent, `R` frames received). Lines are collected in memory and written
with one `write()` of whole lines each time the node is about to wait for the
bus (and at close): a node killed at any moment leaves a log without a torn
line, complete up to its last wait, i.e. missing at most the frames of the
burst it was handling (a write per frame costs more than the rest of a cycle
when both nodes share one interpreter).
"""
from __future__ import annotations

import errno
import os
import socket
import time
from pathlib import Path
from typing import Callable

import can
from can.io.canutils import CanutilsLogWriter
from ddtrack.codegen.errors import DdtrackError

DEFAULT_INTERFACE = "socketcan"
DEFAULT_CHANNEL = "vcan0"


class LinkError(DdtrackError):
    """The bus cannot be opened, or the peer node is gone."""


def bus_config(interface: str | None = None, channel: str | None = None, config_file: str | None = None,
               context: str | None = None) -> dict:
    """Merged python-can configuration: arguments > environment > config file > socketcan/vcan0."""
    env = {**can.util.load_environment_config(), **can.util.load_environment_config(context)}
    try:
        filecfg = {**can.util.load_file_config(config_file), **can.util.load_file_config(config_file, context)}
    except Exception as exc:  # configparser errors: a broken can.conf
        raise LinkError(f"python-can config file: {exc}") from exc
    for src in (env, filecfg):
        if "bustype" in src and not src.get("interface"):
            src["interface"] = src.pop("bustype")
    given = {}
    given["interface"] = interface or env.get("interface") or filecfg.get("interface") or DEFAULT_INTERFACE
    given["channel"] = channel or env.get("channel") or filecfg.get("channel") or DEFAULT_CHANNEL
    try:
        cfg = dict(can.util.load_config(path=config_file, config=given, context=context))
    except (can.CanInterfaceNotImplementedError, ValueError, TypeError) as exc:
        raise LinkError(f"python-can configuration: {exc}") from exc
    return cfg


def af_can_reason() -> str | None:
    """None if this kernel has SocketCAN, else why not."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN"
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        return f"the kernel has no SocketCAN (socket(AF_CAN): {exc.strerror})"
    s.close()
    return None


def vcan_reason(channel: str = DEFAULT_CHANNEL) -> str | None:
    """None if `channel` can be bound with SocketCAN, else why not."""
    why = af_can_reason()
    if why:
        return why
    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    try:
        s.bind((channel,))
    except OSError as exc:
        return f"cannot bind {channel} ({exc.strerror}); bring it up with `ip link add dev {channel} type vcan`"
    finally:
        s.close()
    return None


def open_bus(cfg: dict, *, receive_own_messages: bool = False) -> can.BusABC:
    kw = dict(cfg)
    if kw.get("interface") == "virtual":
        kw.setdefault("receive_own_messages", receive_own_messages)
    try:
        return can.Bus(**kw)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        where = f"{kw.get('interface')} bus on {kw.get('channel')}"
        if kw.get("interface") == "socketcan":
            why = af_can_reason()
            if why:
                raise LinkError(f"cannot open a {where}: {why}; use `--interface virtual`, or run inside "
                                f"`ddtrack hil vm -- ...`") from exc
            ch = kw.get("channel")
            raise LinkError(f"cannot open a {where}: {exc}; is {ch} up? (`ip link add dev {ch} type vcan && "
                            f"ip link set up {ch}`)") from exc
        raise LinkError(f"cannot open a {where}: {exc}") from exc


class _LineSink:
    """Text sink for the log writer: lines are kept until `flush()` writes them in one system call."""

    def __init__(self, path: str | Path) -> None:
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self.parts: list[str] = []

    def write(self, text: str) -> int:
        self.parts.append(text)
        return len(text)

    def flush(self) -> None:
        if self.parts and self.fd >= 0:
            data = "".join(self.parts).encode("ascii", "replace")
            self.parts.clear()
            view = memoryview(data)
            while view:
                n = os.write(self.fd, view)
                view = view[n:]

    def close(self) -> None:
        try:
            self.flush()
        finally:
            if self.fd >= 0:
                os.close(self.fd)
                self.fd = -1


class Port:
    """One node's access to the bus: send / recv, candump log, optional fault injector on the tx side."""

    def __init__(self, bus: can.BusABC, log_path: str | Path, channel_name: str, injector=None,
                 clock: Callable[[], float] = time.time) -> None:
        self.bus = bus
        self.channel = channel_name
        self._sink = _LineSink(log_path)
        self.log = CanutilsLogWriter(self._sink, channel=channel_name)
        self.injector = injector
        self.clock = clock
        self.tx = 0
        self.rx = 0
        self.tx_errors = 0
        self.tx_error_reasons: dict[str, int] = {}
        self.closed = False

    def send(self, frame_id: int, data: bytes) -> float:
        """Send a classic data frame; returns its time stamp. Bus errors are counted, never raised."""
        msg = can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, is_rx=False,
                          channel=self.channel)
        if self.injector is None:
            self.put(msg)
        else:
            for m in self.injector.on_tx(msg):
                self.put(m)
        return msg.timestamp or self.clock()

    def put(self, msg: can.Message) -> None:
        """Put a frame on the bus as it is (the injector uses this too) and log it, stamped now."""
        msg.timestamp = self.clock()
        try:
            self.bus.send(msg)
        except (can.CanError, OSError) as exc:
            # e.g. ENOBUFS when a babbling node fills the queue: the frame is lost, the node goes on.
            key = errno.errorcode.get(getattr(exc, "error_code", None) or 0, type(exc).__name__)
            self.tx_errors += 1
            self.tx_error_reasons[key] = self.tx_error_reasons.get(key, 0) + 1
            return
        msg.is_rx = False
        msg.channel = self.channel
        self.log(msg)
        self.tx += 1

    def recv(self, timeout: float) -> can.Message | None:
        if self.injector is not None:
            for m in self.injector.due(self.clock()):
                self.put(m)
            nxt = self.injector.next_due()
            if nxt is not None:
                timeout = min(timeout, nxt - self.clock())
        if timeout > 0.0:
            self._sink.flush()  # about to wait: the log is complete up to now
        try:
            msg = self.bus.recv(timeout=max(0.0, timeout))
        except (can.CanError, OSError):
            return None
        if msg is None:
            return None
        msg.is_rx = True
        if msg.channel is None:
            msg.channel = self.channel
        self.log(msg)
        self.rx += 1
        return msg

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self.injector is not None:
            self.injector.stop()
            for m in self.injector.flush():
                self.put(m)
        try:
            self.log.stop()
        finally:
            try:
                self.bus.shutdown()
            except Exception:  # shutting down a bus whose peer is gone must not lose the log
                pass
