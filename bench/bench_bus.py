"""Bus benchmark: two processes ping-pong 8-byte frames; prints round-trip p50/p99/max and cycles/s.

Buses: ``unixcan`` (2 processes), python-can ``virtual`` (in-process baseline: 2 threads, since it
cannot cross processes) and ``socketcan:vcan0`` when this machine has it. A last row shows the floor:
bare AF_UNIX datagram sockets between 2 processes, without python-can. Free-running: each ping is sent
as soon as the previous pong arrived, so cycles/s = frames exchanged per second / 2.

    python -m bench.bench_bus [--cycles N]
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time

import can
import numpy as np

from hil.bus.spec import open_bus, socketcan_problem

PING, PONG, STOP = 0x100, 0x200, 0x7FF
WARMUP = 200


def echo(bus: can.BusABC, timeout: float = 10.0) -> None:
    """Answer every ping with a pong carrying the same 8 bytes, until STOP or silence."""
    while True:
        msg = bus.recv(timeout)
        if msg is None or msg.arbitration_id == STOP:
            return
        if msg.arbitration_id == PING:
            bus.send(can.Message(arbitration_id=PONG, is_extended_id=False, data=msg.data))


def ping_pong(bus: can.BusABC, cycles: int) -> tuple[np.ndarray, float]:
    """Round-trip times in µs of ``cycles`` free-running exchanges, and the cycles per second."""
    rtt = np.empty(cycles, dtype=np.float64)
    now = time.perf_counter_ns
    for k in range(WARMUP + cycles):
        if k == WARMUP:
            start = now()
        data = k.to_bytes(8, "little")
        t0 = now()
        bus.send(can.Message(arbitration_id=PING, is_extended_id=False, data=data))
        while True:
            msg = bus.recv(2.0)
            if msg is None:
                raise RuntimeError(f"no pong for ping {k}")
            if msg.arbitration_id == PONG and msg.data == data:
                break
        if k >= WARMUP:
            rtt[k - WARMUP] = (now() - t0) / 1e3
    elapsed = (now() - start) / 1e9
    return rtt, cycles / elapsed


def run_two_processes(spec: str, cycles: int) -> tuple[np.ndarray, float]:
    with open_bus(spec) as bus:
        child = subprocess.Popen(
            [sys.executable, "-m", "bench.bench_bus", "--echo", spec], stdout=subprocess.PIPE, text=True
        )
        try:
            assert child.stdout is not None
            if child.stdout.readline().strip() != "ready":
                raise RuntimeError(f"echo process for {spec} did not start")
            result = ping_pong(bus, cycles)
            bus.send(can.Message(arbitration_id=STOP, is_extended_id=False))
            child.wait(10)
            return result
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()


def run_threads(spec: str, cycles: int) -> tuple[np.ndarray, float]:
    with open_bus(spec) as bus, open_bus(spec) as peer:
        t = threading.Thread(target=echo, args=(peer,), daemon=True)
        t.start()
        try:
            return ping_pong(bus, cycles)
        finally:
            bus.send(can.Message(arbitration_id=STOP, is_extended_id=False))
            t.join(10)


def raw_echo(directory: str) -> None:
    """The floor: bare AF_UNIX datagram echo, no python-can, no frame decoding."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind(os.path.join(directory, "echo"))
        print("ready", flush=True)
        sock.settimeout(10.0)
        peer = os.path.join(directory, "ping")
        while (data := sock.recv(64)) != b"stop":
            sock.sendto(data, peer)


def run_raw_unix(_spec: str, cycles: int) -> tuple[np.ndarray, float]:
    directory = tempfile.mkdtemp(prefix="cb")
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
            sock.bind(os.path.join(directory, "ping"))
            sock.settimeout(2.0)
            child = subprocess.Popen(
                [sys.executable, "-m", "bench.bench_bus", "--raw-echo", directory],
                stdout=subprocess.PIPE,
                text=True,
            )
            try:
                assert child.stdout is not None
                if child.stdout.readline().strip() != "ready":
                    raise RuntimeError("raw AF_UNIX echo process did not start")
                peer = os.path.join(directory, "echo")
                rtt = np.empty(cycles, dtype=np.float64)
                now = time.perf_counter_ns
                for k in range(WARMUP + cycles):
                    if k == WARMUP:
                        start = now()
                    frame = k.to_bytes(32, "little")
                    t0 = now()
                    sock.sendto(frame, peer)
                    if sock.recv(64) != frame:
                        raise RuntimeError(f"raw echo returned a wrong frame at {k}")
                    if k >= WARMUP:
                        rtt[k - WARMUP] = (now() - t0) / 1e3
                elapsed = (now() - start) / 1e9
                sock.sendto(b"stop", peer)
                child.wait(10)
                return rtt, cycles / elapsed
            finally:
                if child.poll() is None:
                    child.kill()
                    child.wait()
    finally:
        shutil.rmtree(directory, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m bench.bench_bus", description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=5000, help="measured round trips per bus (5000)")
    parser.add_argument("--echo", metavar="SPEC", help=argparse.SUPPRESS)  # internal: the echo process
    parser.add_argument("--raw-echo", metavar="DIR", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.raw_echo:
        raw_echo(args.raw_echo)
        return
    if args.echo:
        with open_bus(args.echo) as bus:
            print("ready", flush=True)
            echo(bus)
        return

    channel = f"bench-{os.getpid()}"  # never share a channel with a rig running on this host
    runs: list[tuple[str, str, object]] = [
        (f"unixcan:{channel}", "2 processes", run_two_processes),
        (f"virtual:{channel}", "2 threads, in-process", run_threads),
    ]
    problem = socketcan_problem("vcan0")
    if problem is None:
        runs.append(("socketcan:vcan0", "2 processes", run_two_processes))
    runs.append(("bare AF_UNIX (floor)", "2 processes, no can", run_raw_unix))

    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(
        f"bus round trip, 8-byte frames, free-running, {args.cycles} cycles after {WARMUP} warm-up "
        f"({os.cpu_count()} CPUs, load average {load}: tails on a busy host are the host's)"
    )
    print(f"{'bus':<28} {'how':<22} {'p50 µs':>8} {'p99 µs':>8} {'max µs':>9} {'cycles/s':>9}")
    for spec, how, runner in runs:
        rtt, rate = runner(spec, args.cycles)  # type: ignore[operator]
        p50, p99 = np.percentile(rtt, [50, 99])
        print(f"{spec:<28} {how:<22} {p50:8.1f} {p99:8.1f} {rtt.max():9.1f} {rate:9.0f}")
    if problem is not None:
        print(f"socketcan:vcan0 skipped: {problem}")


if __name__ == "__main__":
    main()
