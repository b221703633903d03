"""The fault-injection proxy on real loopback sockets: seeded loss, order, duplication,
reordering, blackouts, chosen drops, the answers' way back; and its command line as a process.

Every wait is bounded (a deadline, then the assertion says what was missing); no timing is
asserted: delays are checked by the order and the counts they cause, not by a stopwatch.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from fault_proxy import FaultProxy, FaultSpec, FaultSpecError, main, parse_fault_spec

from mavlink_bridge.exit_codes import ExitCode

REPO = Path(__file__).resolve().parents[2]
WAIT_S = 10.0  # a bound far above what loopback needs, for a busy machine


def _udp(port: int = 0) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    s.bind(("127.0.0.1", port))
    return s


@contextmanager
def rig(forward: FaultSpec | None = None, back: FaultSpec | None = None, seed: int = 0
        ) -> Iterator[tuple[FaultProxy, socket.socket, socket.socket]]:  # fmt: skip
    """(proxy, vehicle-side socket, offboard-side socket), all closed afterwards."""
    target = _udp()
    proxy = FaultProxy(("127.0.0.1", 0), target.getsockname(), forward=forward, back=back,
                       seed=seed, duration_s=120.0)  # fmt: skip
    vehicle = _udp()
    proxy.start()
    try:
        yield proxy, vehicle, target
    finally:
        proxy.stop()
        vehicle.close()
        target.close()


def send_numbered(sock: socket.socket, to: tuple[str, int], n: int, gap_s: float = 0.0005
                  ) -> None:  # fmt: skip
    """Datagrams 0..n-1, paced (a burst of 1000 would overflow the socket buffers, and
    the kernel's drop is not the proxy's)."""
    for i in range(n):
        sock.sendto(i.to_bytes(4, "big"), to)
        time.sleep(gap_s)


def receive_until_settled(proxy: FaultProxy, sock: socket.socket, sent: int, direction: str
                          ) -> list[int]:  # fmt: skip
    """Wait (bounded) until the proxy took all `sent` and emptied its queue; drain `sock`."""
    stats = getattr(proxy.stats, direction)
    deadline = time.monotonic() + WAIT_S
    got: list[int] = []
    sock.settimeout(0.05)
    while time.monotonic() < deadline:
        try:
            data, _ = sock.recvfrom(64)
            got.append(int.from_bytes(data, "big"))
            continue
        except TimeoutError:
            pass
        if stats.packets_in == sent and not proxy._queue and len(got) == stats.packets_out:
            return got
    raise AssertionError(f"not settled: {stats} after {WAIT_S} s, received {len(got)}")


def test_clean_proxy_passes_everything_in_order_both_ways() -> None:
    with rig() as (proxy, vehicle, target):
        send_numbered(vehicle, proxy.listen_address, 200)
        assert receive_until_settled(proxy, target, 200, "forward") == list(range(200))
        # the answers go back to the newest sender on the listen side
        send_numbered(target, _proxy_upstream(proxy), 50)
        assert receive_until_settled(proxy, vehicle, 50, "back") == list(range(50))
    assert proxy.stats.forward.dropped == proxy.stats.back.dropped == 0


def _proxy_upstream(proxy: FaultProxy) -> tuple[str, int]:
    host, port = proxy._upstream.getsockname()[:2]
    return str(host), int(port)


def test_seeded_loss_is_reproducible_and_near_its_probability() -> None:
    runs = []
    for _ in range(2):
        with rig(forward=FaultSpec(loss=0.2), seed=7) as (proxy, vehicle, target):
            send_numbered(vehicle, proxy.listen_address, 1000)
            runs.append(receive_until_settled(proxy, target, 1000, "forward"))
            assert proxy.stats.forward.dropped_loss == 1000 - len(runs[-1])
    assert runs[0] == runs[1]  # the same seed drops the same datagrams
    lost = 1000 - len(runs[0])
    # binomial(1000, 0.2): mean 200, sd 12.6; 5 sd either side
    assert 137 <= lost <= 263
    assert runs[0] == sorted(runs[0])  # loss alone never reorders
    with rig(forward=FaultSpec(loss=0.2), seed=8) as (proxy, vehicle, target):
        send_numbered(vehicle, proxy.listen_address, 1000)
        assert receive_until_settled(proxy, target, 1000, "forward") != runs[0]


def test_delay_with_jitter_keeps_the_order_reorder_does_not() -> None:
    spec = FaultSpec(delay_ms=20.0, jitter_ms=15.0)
    with rig(forward=spec, seed=3) as (proxy, vehicle, target):
        send_numbered(vehicle, proxy.listen_address, 100, gap_s=0.001)
        assert receive_until_settled(proxy, target, 100, "forward") == list(range(100))
        assert proxy.stats.forward.delayed == 100
    spec = FaultSpec(reorder=0.2, reorder_ms=30.0)
    with rig(forward=spec, seed=3) as (proxy, vehicle, target):
        send_numbered(vehicle, proxy.listen_address, 100, gap_s=0.002)
        got = receive_until_settled(proxy, target, 100, "forward")
    assert sorted(got) == list(range(100))  # nothing lost, nothing doubled
    assert got != list(range(100))
    late = proxy.stats.forward.reordered
    assert 5 <= late <= 40  # binomial(100, 0.2): 20 +- 4
    # a held-back datagram arrives after at least one sent later
    overtaken = sum(1 for i, v in enumerate(got) if any(w < v for w in got[i + 1 :]))
    assert overtaken >= 1


def test_duplication_sends_some_datagrams_twice() -> None:
    with rig(forward=FaultSpec(dup=0.3), seed=5) as (proxy, vehicle, target):
        send_numbered(vehicle, proxy.listen_address, 300)
        got = receive_until_settled(proxy, target, 300, "forward")
    dups = proxy.stats.forward.duplicated
    assert len(got) == 300 + dups and sorted(set(got)) == list(range(300))
    assert 50 <= dups <= 130  # binomial(300, 0.3): 90 +- 8
    assert sum(1 for v in set(got) if got.count(v) == 2) == dups


def test_chosen_drops_and_the_back_direction_are_independent() -> None:
    with rig(forward=FaultSpec(drop=(1, 5)), back=FaultSpec(drop=(2,))) as (p, vehicle, target):
        send_numbered(vehicle, p.listen_address, 10)
        assert receive_until_settled(p, target, 10, "forward") == [1, 2, 3, 5, 6, 7, 8, 9]
        send_numbered(target, _proxy_upstream(p), 4)
        assert receive_until_settled(p, vehicle, 4, "back") == [0, 2, 3]
    assert p.stats.forward.dropped_chosen == 2 and p.stats.back.dropped_chosen == 1


def test_a_blackout_drops_everything_inside_its_window() -> None:
    with rig(forward=FaultSpec(blackouts=(parse_fault_spec("blackout=0+600").blackouts)),
             back=FaultSpec()) as (proxy, vehicle, target):  # fmt: skip
        send_numbered(vehicle, proxy.listen_address, 20)
        assert receive_until_settled(proxy, target, 20, "forward") == []
    assert proxy.stats.forward.dropped_blackout == 20


def test_fault_specs_parse_and_refuse() -> None:
    spec = parse_fault_spec("loss=0.2, delay_ms=50,jitter_ms=5,blackout=10+2.5,drop=3,drop=9")
    assert spec.loss == 0.2 and spec.delay_ms == 50 and spec.jitter_ms == 5
    assert [(b.start_s, b.length_s) for b in spec.blackouts] == [(10.0, 2.5)]
    assert spec.drop == (3, 9)
    assert parse_fault_spec("dup=0.1", spec).loss == 0.2  # layered on a base
    for bad in ("loss=1.5", "loss", "nope=1", "delay_ms=-1", "blackout=3", "drop=0",
                "loss=abc"):  # fmt: skip
        with pytest.raises(FaultSpecError):
            parse_fault_spec(bad)


def test_cli_usage_errors_are_one_line_with_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--listen", "127.0.0.1:0", "--target", "127.0.0.1:9", "--both", "loss=2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "loss = 2.0 is not a probability" in err
    assert main(["--listen", "127.0.0.1:70000", "--target", "127.0.0.1:9"]) == ExitCode.USAGE
    assert "the port must be 0..65535" in capsys.readouterr().err
    assert main(["--help"]) == ExitCode.OK
    assert "degrades a MAVLink link on purpose" in capsys.readouterr().out


def test_cli_cannot_bind_a_used_port_exit_5(capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        assert main(["--listen", f"127.0.0.1:{port}", "--target", "127.0.0.1:9"]) == 5
    assert "cannot bind" in capsys.readouterr().err


def test_the_proxy_as_a_process_forwards_and_writes_its_summary(tmp_path: Path) -> None:
    target = _udp()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        listen_port = probe.getsockname()[1]
    summary = tmp_path / "proxy.json"
    args = [sys.executable, "-m", "tools.fault_proxy", "--listen", f"127.0.0.1:{listen_port}",
            "--target", f"127.0.0.1:{target.getsockname()[1]}", "--forward", "drop=2",
            "--seed", "1", "--duration-s", "60", "--max-packets", "5",
            "--json", str(summary)]  # fmt: skip
    proc = subprocess.Popen(args, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)  # fmt: skip
    vehicle = _udp()
    try:
        assert proc.stdout is not None
        banner = proc.stdout.readline()
        assert "fault proxy:" in banner and "forward drop=2" in banner
        send_numbered(vehicle, ("127.0.0.1", listen_port), 5)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        vehicle.close()
    target.settimeout(2.0)
    got = [int.from_bytes(target.recvfrom(64)[0], "big") for _ in range(4)]
    target.close()
    assert proc.returncode == 0, out
    assert got == [0, 2, 3, 4]
    assert "5 packets forwarded" in out and "dropped 1" in out
    data = json.loads(summary.read_text())
    assert data["forward"]["packets_in"] == 5 and data["forward"]["dropped_chosen"] == 1
    assert data["back"]["packets_in"] == 0
