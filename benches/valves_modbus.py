"""Modbus TCP write round trip on loopback: puj's valve sink (one FC16 of 16 registers per
write, optionally + one FC4 read-back) against puj's own server and against a pymodbus server.

    .venv/bin/python benches/valves_modbus.py [--writes 3000]

Prints median and p99 per write (µs). The time of ``Valves.write`` from Python includes the
binding (well under 1 µs) and the scaling; the rest is the request/response on loopback.
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import time

import numpy as np

import puj
from puj.drivers import valves

PYMODBUS_SERVER = """
import sys
from pymodbus.datastore import ModbusDeviceContext, ModbusSequentialDataBlock, ModbusServerContext
from pymodbus.server import StartTcpServer
port = int(sys.argv[1])
StartTcpServer(ModbusServerContext(devices=ModbusDeviceContext(
    hr=ModbusSequentialDataBlock(1, [0] * 32), ir=ModbusSequentialDataBlock(1, [0] * 32))),
    address=("127.0.0.1", port))
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait(port: int) -> None:
    for _ in range(400):
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.05)
    raise RuntimeError(f"nothing listens on {port}")


def measure(port: int, read_back: bool, writes: int) -> tuple[float, float]:
    c = puj.Config.paper_arm().merged(
        f'[valves]\nbackend = "modbus_tcp"\ntimeout_s = 1.0\n'
        f"[valves.modbus]\nport = {port}\nread_back = {str(read_back).lower()}\n"
    )
    v = valves.open(c)
    rng = np.random.default_rng(0)
    cmds = rng.uniform(0, 2e5, size=(64, 4, 4))
    for k in range(200):  # warm-up
        v.write(cmds[k % 64])
    t = np.empty(writes)
    for k in range(writes):
        t0 = time.perf_counter_ns()
        v.write(cmds[k % 64])
        t[k] = time.perf_counter_ns() - t0
    v.close()
    return float(np.median(t) / 1e3), float(np.percentile(t, 99) / 1e3)


def measure_pymodbus_client(port: int, writes: int) -> tuple[float, float]:
    """The same FC16 of 16 registers from pymodbus's synchronous client (the baseline)."""
    from pymodbus.client import ModbusTcpClient

    client = ModbusTcpClient("127.0.0.1", port=port)
    assert client.connect()
    rng = np.random.default_rng(0)
    regs = rng.integers(0, 2000, size=(64, 16)).tolist()
    for k in range(200):
        client.write_registers(0, regs[k % 64])
    t = np.empty(writes)
    for k in range(writes):
        t0 = time.perf_counter_ns()
        client.write_registers(0, regs[k % 64])
        t[k] = time.perf_counter_ns() - t0
    client.close()
    return float(np.median(t) / 1e3), float(np.percentile(t, 99) / 1e3)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--writes", type=int, default=3000)
    a = ap.parse_args()
    own = valves.ModbusServer(0, holding=32, input=32)
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-c", PYMODBUS_SERVER, str(port)])
    try:
        wait(port)
        print("| client | server | request(s) per write | median (µs) | p99 (µs) |")
        print("|---|---|---|---:|---:|")
        for name, p in [("puj ModbusServer", own.port), ("pymodbus server", port)]:
            for rb in (False, True):
                med, p99 = measure(p, rb, a.writes)
                what = "FC16 + FC4" if rb else "FC16"
                print(f"| puj Valves.write | {name} | {what} | {med:.0f} | {p99:.0f} |")
            med, p99 = measure_pymodbus_client(p, a.writes)
            print(f"| pymodbus client | {name} | FC16 | {med:.0f} | {p99:.0f} |")
    finally:
        own.stop()
        proc.kill()
        proc.wait()


if __name__ == "__main__":
    main()
