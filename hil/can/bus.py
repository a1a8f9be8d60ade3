"""The bus under the HIL nodes: python-can configuration, logging, and a `Port` per node.

Configuration is python-can's own (`can.util`): command-line arguments win,
then `CAN_INTERFACE` / `CAN_CHANNEL` / `CAN_CONFIG`, then the config files
(`~/can.conf`, `/etc/can.conf`, `~/.canrc`); with none of them the link is
socketcan on vcan0.

A `Port` sends and receives through one bus and writes every frame it puts on
or takes off the bus to a log in the format of its extension (python-can's
writers, as `can.Logger` picks them: `.log` candump -L, `.asc`, `.blf`; in a
candump log `T` marks frames sent, `R` frames received). Candump lines are collected in memory and written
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
from collections import deque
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


LOG_FORMATS = (".log", ".asc", ".blf")  # candump -L, Vector ASC, Vector BLF: python-can's writers


def log_writer(path: str | Path, channel: str):
    """The python-can writer `can.Logger` picks for the file's extension. For `.log` (candump) the lines go
    through a `_LineSink`, so a killed node leaves no torn line; ASC and BLF are python-can's own files
    (a BLF is complete only after a clean stop: its header is written last)."""
    path = Path(path)
    if path.suffix not in LOG_FORMATS:
        raise DdtrackError(f"log {path}: the format must be one of {', '.join(LOG_FORMATS)} (by extension)")
    if path.suffix == ".log":
        return CanutilsLogWriter(_LineSink(path), channel=channel)
    return can.Logger(str(path))


def quantize(t: float) -> float:
    """A time stamp as the log stores it (microseconds, the candump and ASC resolution): the value the node
    decides with is the value a reader of its log gets back."""
    return float(f"{t:.6f}")


ECHO_WINDOW = 1.0  # [s] a frame of ours that comes back within this long is our own echo


class Port:
    """One node's access to the bus: send / recv, the log, optional fault injector on the tx side.

    Every frame is stamped with this node's own clock (monotonic, microseconds): frames sent with the time
    they were sent, frames received with the time this node took them off its receive queue (the time it
    saw them), never the sender's. So each log is monotonic and holds what its node decided on. The log
    names the channel as the user did (`channel_name`), whatever the bus calls it internally.

    A frame of our own that the bus hands back (an echo: one of our own IDs with the data of a frame we sent
    in the last `ECHO_WINDOW`; python-can's `is_rx` cannot tell, SocketCAN sets it False for every frame
    made on this host) is counted in `echoes`, not delivered and not logged again: the log has it once."""

    def __init__(self, bus: can.BusABC, log_path: str | Path, channel_name: str, injector=None,
                 clock: Callable[[], float] = time.monotonic, own_ids=()) -> None:
        self.bus = bus
        self.channel = channel_name
        self.log = log_writer(log_path, channel_name)
        self._sink = getattr(self.log, "file", None)
        self.injector = injector
        self.clock = clock
        self.own_ids = frozenset(own_ids)
        self._sent: deque = deque()  # (time, (id, data)) of our frames in the last ECHO_WINDOW, oldest first
        self._pending: dict[tuple, deque] = {}  # (id, data) -> times of those not echoed yet
        self.last = 0.0
        self.tx = 0
        self.rx = 0
        self.echoes = 0
        self.tx_errors = 0
        self.tx_error_reasons: dict[str, int] = {}
        self.closed = False

    def now(self) -> float:
        """This node's clock, as it logs it: quantized and never going back."""
        t = quantize(self.clock())
        if t < self.last:
            t = self.last
        self.last = t
        return t

    def after(self, t: float) -> float:
        """A time stamp strictly after `t` and not before now (a node step that must be told apart in the log)."""
        u = self.now()
        if u <= t:
            u = quantize(t + 1e-6)
            self.last = u
        return u

    def send(self, frame_id: int, data: bytes, at: float | None = None) -> float:
        """Send a classic data frame; returns its time stamp (`at`: the node's step time). Bus errors are
        counted, never raised."""
        msg = can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, is_rx=False,
                          channel=self.channel)
        if self.injector is None:
            self.put(msg, at)
        else:
            for m in self.injector.on_tx(msg):
                self.put(m, at)
            stall = self.injector.take_stall()
            if stall > 0.0:  # the `stall` fault: this node stops running (its receive queue fills meanwhile)
                self._wait_flush()
                time.sleep(stall)
        return msg.timestamp or self.now()

    def put(self, msg: can.Message, at: float | None = None) -> None:
        """Put a frame on the bus as it is (the injector uses this too) and log it, stamped now (or `at`)."""
        msg.timestamp = self.now() if at is None else max(at, self.last)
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
        if self.own_ids:
            key = (msg.arbitration_id, bytes(msg.data))
            self._sent.append((msg.timestamp, key))
            self._pending.setdefault(key, deque()).append(msg.timestamp)

    def _is_echo(self, msg: can.Message) -> bool:
        # Not python-can's is_rx alone: SocketCAN marks every frame made on this host is_rx=False (vcan: all).
        if msg.arbitration_id not in self.own_ids or msg.is_extended_id or msg.is_error_frame:
            return False
        sent, pending = self._sent, self._pending
        old = self.last - ECHO_WINDOW
        while sent and sent[0][0] < old:  # forget frames sent too long ago (a bus that does not echo)
            t, key = sent.popleft()
            q = pending.get(key)
            if q and q[0] == t:
                q.popleft()
                if not q:
                    del pending[key]
        key = (msg.arbitration_id, bytes(msg.data))
        q = pending.get(key)
        if not q:
            return False
        q.popleft()  # the oldest of ours with this ID and data came back
        if not q:
            del pending[key]
        return True

    def _wait_flush(self) -> None:
        if self._sink is not None:
            self._sink.flush()  # about to wait: the log is complete up to now

    def release_due(self, at: float | None = None) -> None:
        """Frames the fault injector delayed whose time has come go out now (stamped `at`)."""
        if self.injector is not None:
            for m in self.injector.due(self.clock()):
                self.put(m, at)

    def recv(self, timeout: float, at: float | None = None, after: float | None = None,
             release: bool = True) -> can.Message | None:
        """One frame, stamped with the time it was taken off the queue (or `at`; or strictly after `after`),
        or None after `timeout`. `release`: delayed frames of the injector go out first."""
        if self.injector is not None:
            if release:
                self.release_due()
            nxt = self.injector.next_due()
            if nxt is not None:
                timeout = min(timeout, nxt - self.clock())
        if timeout > 0.0:
            self._wait_flush()
        end = self.clock() + max(0.0, timeout)
        while True:
            try:
                msg = self.bus.recv(timeout=max(0.0, end - self.clock()))
            except (can.CanError, OSError):
                return None
            if msg is None:
                return None
            if self._is_echo(msg):
                self.echoes += 1
                continue  # the rest of the wait (or, with none left, what is already queued)
            break
        msg.timestamp = at if at is not None else self.after(after) if after is not None else self.now()
        msg.is_rx = True
        msg.channel = self.channel
        self.log(msg)
        self.rx += 1
        return msg

    def recv_batch(self, timeout: float, limit: int, after: float | None = None,
                   release: bool = True) -> tuple[float, list[can.Message]]:
        """Wait up to `timeout` for a frame, then take everything already queued (at most `limit`): one
        time stamp for all of them (the time the node saw the batch, strictly after `after`), returned first."""
        first = self.recv(timeout, after=after, release=release)
        if first is None:
            return (self.now() if after is None else self.after(after)), []
        t = first.timestamp
        batch = [first]
        while len(batch) < limit:
            m = self.recv(0.0, at=t, release=False)
            if m is None:
                break
            batch.append(m)
        return t, batch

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
