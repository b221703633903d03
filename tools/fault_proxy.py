"""A UDP proxy that degrades a link on purpose: loss, delay with jitter, duplication,
reordering, blackouts, dropping chosen datagrams, per direction, seeded, bounded in time.

It sits between a vehicle (or the plant simulator) and the offboard process:

    plant --udpout--> [listen] fault proxy [target] --> offboard's udpin

    slung-plant-sim --link udpout:127.0.0.1:14600 ...
    slung-fault-proxy --listen 127.0.0.1:14600 --target 127.0.0.1:14540 \
        --both loss=0.2 --both delay_ms=50 --seed 1 --duration-s 60
    slung-offboard --connect udpin:127.0.0.1:14540 ...

"forward" is what comes in on `--listen` and goes to `--target` (here: the vehicle's
telemetry), "back" is what comes from the target and goes to the newest sender on the listen
side (here: the offboard's setpoints and commands). Each direction has its own fault spec and
its own random stream (seed, direction), and every datagram draws the same random numbers
whatever happens to it, so a run with the same seed and the same traffic does the same thing.

Fault keys (`--forward KEY=VALUE`, `--back ...`, `--both ...`; repeatable, comma lists too):

| key | meaning |
|---|---|
| loss | probability that a datagram is dropped |
| delay_ms | fixed delay |
| jitter_ms | uniform extra delay in [-jitter, +jitter] (clipped at 0); order is kept |
| dup | probability that a datagram is sent twice |
| reorder | probability that a datagram is held back by `reorder_ms` (and so overtaken) |
| reorder_ms | how long a reordered datagram is held back (default 30) |
| blackout | START+LENGTH in seconds since the proxy started: everything in it is dropped |
| drop | the N-th datagram of the direction (1-based) is dropped (repeatable) |

Exit codes (mavlink_bridge.exit_codes): 0 done (duration, packet bound, Ctrl-C, SIGTERM);
2 bad command line or fault spec; 4 the JSON summary cannot be written; 5 a socket cannot
be bound.
"""

from __future__ import annotations

import argparse
import heapq
import json
import random
import select
import signal
import socket
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from types import FrameType
from typing import Any

from mavlink_bridge.cli_args import usage_exit_code
from mavlink_bridge.exit_codes import ExitCode

MAX_DATAGRAM = 65535
RECEIVE_BUFFER_BYTES = 1 << 20
DEFAULT_REORDER_MS = 30.0
Address = tuple[str, int]
_NUMBER_KEYS = ("loss", "delay_ms", "jitter_ms", "dup", "reorder", "reorder_ms")


class FaultSpecError(ValueError):
    """A fault spec that cannot be understood (a bad key, value or range)."""


@dataclass(frozen=True)
class Blackout:
    start_s: float
    length_s: float

    def covers(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.start_s + self.length_s


@dataclass(frozen=True)
class FaultSpec:
    """What one direction does to its datagrams (all zero: a clean pass-through)."""

    loss: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0
    reorder_ms: float = DEFAULT_REORDER_MS
    blackouts: tuple[Blackout, ...] = ()
    drop: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        for name in ("loss", "dup", "reorder"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise FaultSpecError(f"{name} = {p} is not a probability in [0, 1]")
        for name in ("delay_ms", "jitter_ms", "reorder_ms"):
            if getattr(self, name) < 0.0:
                raise FaultSpecError(f"{name} = {getattr(self, name)} must not be negative")
        if any(n < 1 for n in self.drop):
            raise FaultSpecError("drop counts datagrams from 1")

    @property
    def clean(self) -> bool:
        return self == FaultSpec()

    def describe(self) -> str:
        if self.clean:
            return "clean"
        parts = [
            f"{k}={v:g}"
            for k, v in (
                ("loss", self.loss),
                ("delay_ms", self.delay_ms),
                ("jitter_ms", self.jitter_ms),
                ("dup", self.dup),
                ("reorder", self.reorder),
            )
            if v
        ]
        if self.reorder:
            parts.append(f"reorder_ms={self.reorder_ms:g}")
        parts += [f"blackout={b.start_s:g}+{b.length_s:g}" for b in self.blackouts]
        parts += [f"drop={n}" for n in self.drop]
        return ",".join(parts)


def parse_fault_spec(text: str, base: FaultSpec | None = None) -> FaultSpec:
    """`loss=0.2,delay_ms=50,blackout=10+2,drop=7` on top of `base` (FaultSpecError if bad)."""
    spec = base or FaultSpec()
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep:
            raise FaultSpecError(f"{item!r} is not KEY=VALUE")
        try:
            if key == "blackout":
                start, plus, length = value.partition("+")
                if not plus:
                    raise ValueError
                b = Blackout(float(start), float(length))
                if b.start_s < 0 or b.length_s <= 0:
                    raise FaultSpecError(f"blackout {value}: START >= 0 and LENGTH > 0")
                spec = replace(spec, blackouts=(*spec.blackouts, b))
            elif key == "drop":
                spec = replace(spec, drop=(*spec.drop, int(value)))
            elif key in _NUMBER_KEYS:
                numbers = {k: float(getattr(spec, k)) for k in _NUMBER_KEYS}
                numbers[key] = float(value)
                spec = FaultSpec(
                    loss=numbers["loss"],
                    delay_ms=numbers["delay_ms"],
                    jitter_ms=numbers["jitter_ms"],
                    dup=numbers["dup"],
                    reorder=numbers["reorder"],
                    reorder_ms=numbers["reorder_ms"],
                    blackouts=spec.blackouts,
                    drop=spec.drop,
                )
            else:
                raise FaultSpecError(
                    f"unknown fault key {key!r} (loss, delay_ms, jitter_ms, dup, reorder, "
                    "reorder_ms, blackout, drop)"
                )
        except FaultSpecError:
            raise
        except ValueError:
            raise FaultSpecError(f"{item!r}: the value is not a number") from None
    return spec


@dataclass
class DirectionStats:
    """What one direction did (counts of datagrams)."""

    packets_in: int = 0
    packets_out: int = 0
    dropped_loss: int = 0
    dropped_blackout: int = 0
    dropped_chosen: int = 0
    duplicated: int = 0
    delayed: int = 0
    reordered: int = 0
    unroutable: int = 0  # back-direction datagrams before anyone sent on the listen side
    max_queued: int = 0

    @property
    def dropped(self) -> int:
        return self.dropped_loss + self.dropped_blackout + self.dropped_chosen


@dataclass
class ProxyStats:
    forward: DirectionStats = field(default_factory=DirectionStats)
    back: DirectionStats = field(default_factory=DirectionStats)
    wall_s: float = 0.0
    stop_reason: str = ""

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"wall_s": round(self.wall_s, 3), "stop_reason": self.stop_reason}
        for name in ("forward", "back"):
            d: DirectionStats = getattr(self, name)
            out[name] = {**asdict(d), "dropped": d.dropped}
        return out

    def describe(self) -> str:
        lines = [f"fault proxy: {self.stop_reason} after {self.wall_s:.1f} s"]
        for name in ("forward", "back"):
            d: DirectionStats = getattr(self, name)
            lines.append(
                f"  {name:7s} in {d.packets_in}  out {d.packets_out}  dropped {d.dropped} "
                f"(loss {d.dropped_loss}, blackout {d.dropped_blackout}, chosen "
                f"{d.dropped_chosen})  duplicated {d.duplicated}  delayed {d.delayed}  "
                f"reordered {d.reordered}"
                + (f"  unroutable {d.unroutable}" if d.unroutable else "")
            )
        return "\n".join(lines)


class _Direction:
    """The random decisions of one direction; pure (the clock and sockets are the proxy's)."""

    def __init__(self, spec: FaultSpec, seed: int, index: int) -> None:
        self.spec = spec
        self.rng = random.Random(seed * 2 + index)
        self.stats = DirectionStats()
        self.last_release_s = 0.0

    def plan(self, now_s: float, since_start_s: float) -> list[float]:
        """Release times of the copies of one datagram received at `now_s` ([] = dropped)."""
        s, st = self.spec, self.stats
        st.packets_in += 1
        # The same four draws for every datagram: the fate of datagram n depends on n only.
        u_loss, u_dup, u_reorder, u_jitter = (self.rng.random() for _ in range(4))
        if st.packets_in in s.drop:
            st.dropped_chosen += 1
            return []
        if any(b.covers(since_start_s) for b in s.blackouts):
            st.dropped_blackout += 1
            return []
        if u_loss < s.loss:
            st.dropped_loss += 1
            return []
        delay_s = max(0.0, s.delay_ms + (2.0 * u_jitter - 1.0) * s.jitter_ms) / 1e3
        release = max(now_s + delay_s, self.last_release_s)  # jitter keeps the order
        if u_reorder < s.reorder:
            st.reordered += 1
            release_out = release + s.reorder_ms / 1e3  # held back: the next ones overtake it
        else:
            self.last_release_s = release
            release_out = release
        if release_out > now_s:
            st.delayed += 1
        times = [release_out]
        if u_dup < s.dup:
            st.duplicated += 1
            times.append(release_out)
        return times


class FaultProxy:
    """The proxy as a library: `start()` runs it in a thread, `stop()` returns its stats.

    `listen` is bound (port 0: any free port, see `listen_address`); datagrams from it go to
    `target` from a second socket, whose answers go back to the newest listen-side sender.
    """

    def __init__(
        self,
        listen: Address,
        target: Address,
        *,
        forward: FaultSpec | None = None,
        back: FaultSpec | None = None,
        seed: int = 0,
        duration_s: float | None = None,
        max_packets: int | None = None,
    ) -> None:
        self.target = target
        self.duration_s = duration_s
        self.max_packets = max_packets
        self.forward = _Direction(forward or FaultSpec(), seed, 0)
        self.back = _Direction(back or FaultSpec(), seed, 1)
        self.stats = ProxyStats(self.forward.stats, self.back.stats)
        self._listen = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._upstream = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for sock in (self._listen, self._upstream):  # room for bursts (the kernel may cap it)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        try:
            self._listen.bind(listen)
            self._upstream.bind((listen[0], 0))
        except OSError:
            self._listen.close()
            self._upstream.close()
            raise
        self._peer: Address | None = None  # the newest sender on the listen side
        self._queue: list[tuple[float, int, int, bytes]] = []  # (release, order, dir, data)
        self._order = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = time.monotonic()

    @property
    def listen_address(self) -> Address:
        host, port = self._listen.getsockname()[:2]
        return str(host), int(port)

    # -- running -----------------------------------------------------------------------------
    def start(self) -> FaultProxy:
        self._thread = threading.Thread(target=self.run, name="fault-proxy", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> ProxyStats:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        return self.stats

    def request_stop(self, reason: str = "stopped") -> None:
        self.stats.stop_reason = self.stats.stop_reason or reason
        self._stop.set()

    def __enter__(self) -> FaultProxy:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def run(self) -> ProxyStats:
        """Forward until stopped, the duration is over or the packet bound is reached."""
        self._t0 = time.monotonic()
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                if self.duration_s is not None and now - self._t0 >= self.duration_s:
                    self.request_stop(f"duration {self.duration_s:g} s reached")
                    break
                self._release_due(now)
                timeout = 0.05
                if self._queue:
                    timeout = min(timeout, max(0.0, self._queue[0][0] - now))
                readable, _, _ = select.select([self._listen, self._upstream], [], [], timeout)
                for sock in readable:
                    self._receive(sock)
                if self.max_packets is not None and self._packets_in() >= self.max_packets:
                    self.request_stop(f"{self.max_packets} packets forwarded")
            self._release_due(time.monotonic(), flush=False)
        finally:
            self.stats.stop_reason = self.stats.stop_reason or "stopped"
            self.stats.wall_s = time.monotonic() - self._t0
            self._listen.close()
            self._upstream.close()
        return self.stats

    def _packets_in(self) -> int:
        return self.forward.stats.packets_in + self.back.stats.packets_in

    def _receive(self, sock: socket.socket) -> None:
        try:
            data, addr = sock.recvfrom(MAX_DATAGRAM)
        except OSError:  # ICMP port unreachable from an earlier send: nobody there yet
            return
        now = time.monotonic()
        if sock is self._listen:
            self._peer = (str(addr[0]), int(addr[1]))
            direction, index = self.forward, 0
        else:
            direction, index = self.back, 1
        for release in direction.plan(now, now - self._t0):
            heapq.heappush(self._queue, (release, self._order, index, data))
            self._order += 1
        direction.stats.max_queued = max(direction.stats.max_queued, len(self._queue))
        self._release_due(now)

    def _release_due(self, now: float, *, flush: bool = False) -> None:
        while self._queue and (flush or self._queue[0][0] <= now):
            _, _, index, data = heapq.heappop(self._queue)
            if index == 0:
                self._send(self._upstream, data, self.target, self.forward.stats)
            elif self._peer is None:
                self.back.stats.unroutable += 1
            else:
                self._send(self._listen, data, self._peer, self.back.stats)

    @staticmethod
    def _send(sock: socket.socket, data: bytes, to: Address, stats: DirectionStats) -> None:
        try:
            sock.sendto(data, to)
            stats.packets_out += 1
        except OSError:  # the far end is not listening (yet): like a lost datagram
            stats.unroutable += 1


# -- the command line --------------------------------------------------------------------------
def _address(text: str) -> Address:
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise argparse.ArgumentTypeError(f"{text!r} is not HOST:PORT")
    try:
        number = int(port)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: the port is not a number") from None
    if not 0 <= number <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: the port must be 0..65535")
    return host, number


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="slung-fault-proxy",
        description=(
            "A UDP proxy that degrades a MAVLink link on purpose (loss, delay with jitter, "
            "duplication, reordering, blackouts, chosen datagrams), per direction, seeded and "
            "bounded in time. 'forward' = from --listen to --target, 'back' = the answers. "
            "Prints what it did at the end."
        ),
        epilog=(
            "Fault keys: loss=P, delay_ms=MS, jitter_ms=MS, dup=P, reorder=P, reorder_ms=MS, "
            "blackout=START+LENGTH (seconds since start), drop=N (the N-th datagram). "
            "Example: slung-fault-proxy --listen 127.0.0.1:14600 --target 127.0.0.1:14540 "
            "--both loss=0.2,delay_ms=50 --seed 1 --duration-s 60. Exit codes: 0 done, "
            "2 bad command line, 4 summary not writable, 5 a socket cannot be bound."
        ),
    )
    p.add_argument(
        "--listen",
        type=_address,
        required=True,
        metavar="HOST:PORT",
        help="where the vehicle side sends (a plant's --link udpout:HOST:PORT)",
    )
    p.add_argument(
        "--target",
        type=_address,
        required=True,
        metavar="HOST:PORT",
        help="where to forward to (the offboard's --connect udpin:HOST:PORT)",
    )
    for name, what in (("forward", "listen -> target"), ("back", "target -> listen"),
                       ("both", "both directions")):  # fmt: skip
        p.add_argument(f"--{name}", action="append", default=[], metavar="KEY=VALUE[,...]",
                       help=f"faults for {what} (repeatable)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--duration-s",
        type=float,
        default=None,
        metavar="S",
        help="stop after S seconds (default: until Ctrl-C or SIGTERM)",
    )
    p.add_argument(
        "--max-packets",
        type=int,
        default=None,
        metavar="N",
        help="stop after N datagrams in (both directions)",
    )
    p.add_argument(
        "--json", type=Path, default=None, metavar="FILE", help="also write the summary as JSON"
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error it printed
        return usage_exit_code(exc)
    try:
        both = FaultSpec()
        for text in args.both:
            both = parse_fault_spec(text, both)
        forward, back = both, both
        for text in args.forward:
            forward = parse_fault_spec(text, forward)
        for text in args.back:
            back = parse_fault_spec(text, back)
    except FaultSpecError as exc:
        print(f"slung-fault-proxy: error: {exc}", file=sys.stderr)
        return ExitCode.USAGE
    if args.duration_s is not None and args.duration_s <= 0:
        print("slung-fault-proxy: error: --duration-s must be positive", file=sys.stderr)
        return ExitCode.USAGE
    try:
        proxy = FaultProxy(args.listen, args.target, forward=forward, back=back, seed=args.seed,
                           duration_s=args.duration_s, max_packets=args.max_packets)  # fmt: skip
    except OSError as exc:
        print(f"slung-fault-proxy: error: cannot bind {args.listen}: {exc}", file=sys.stderr)
        return ExitCode.LINK

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        proxy.request_stop(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, on_signal)
    host, port = proxy.listen_address
    print(
        f"fault proxy: {host}:{port} -> {args.target[0]}:{args.target[1]}; forward "
        f"{forward.describe()}; back {back.describe()}; seed {args.seed}",
        flush=True,
    )
    try:
        stats = proxy.run()
    except KeyboardInterrupt:
        stats = proxy.stats
        stats.stop_reason = "interrupted"
    print(stats.describe(), flush=True)
    if args.json is not None:
        try:
            args.json.write_text(json.dumps(stats.as_dict(), indent=2) + "\n")
        except OSError as exc:
            print(f"slung-fault-proxy: error: cannot write {args.json}: {exc}", file=sys.stderr)
            return ExitCode.FILE
    return ExitCode.OK


if __name__ == "__main__":
    sys.exit(main())
