"""`python -m sitl vehicle ...`: the simulated PX4 vehicle on UDP, like PX4 SITL."""

from __future__ import annotations

import argparse
import asyncio
import contextlib

from .battery import BatteryParams
from .px4 import Fault, SimParams
from .udp import DEFAULT_LISTEN, DEFAULT_SEND_TO, UdpVehicle


def _addr(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    return (host or "127.0.0.1", int(port))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m sitl", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    v = sub.add_parser("vehicle", help="simulated PX4 vehicle on UDP")
    v.add_argument(
        "--listen",
        type=_addr,
        default=DEFAULT_LISTEN,
        help="address to receive MAVLink on (default 127.0.0.1:14580)",
    )
    v.add_argument(
        "--send-to",
        type=_addr,
        default=DEFAULT_SEND_TO,
        help="where MAVSDK listens (default 127.0.0.1:14540)",
    )
    v.add_argument("--battery-start", type=float, default=100.0, help="start level, percent")
    v.add_argument("--battery-drain", type=float, default=1.0, help="drain factor")
    v.add_argument("--battery-failsafe", choices=["hold", "land", "none"], default="hold")
    v.add_argument("--position-noise", type=float, default=0.02, help="std, m")
    v.add_argument("--seed", type=int, default=0)
    v.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND:START:DURATION[:MAG]",
        help="e.g. link_loss:30:3 or gps_noise:20:5:1.5 (repeatable)",
    )
    args = ap.parse_args(argv)
    faults = []
    for f in args.fault:
        kind, start, dur, *mag = f.split(":")
        faults.append(Fault(kind, float(start), float(dur), float(mag[0]) if mag else 0.0))
    params = SimParams(
        position_noise_m=args.position_noise,
        seed=args.seed,
        battery_failsafe=args.battery_failsafe,
        faults=faults,
        battery=BatteryParams(start_percent=args.battery_start, drain_factor=args.battery_drain),
    )
    print(
        f"simulated PX4 vehicle: listening on {args.listen[0]}:{args.listen[1]}, "
        f"sending to {args.send_to[0]}:{args.send_to[1]}",
        flush=True,
    )
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(UdpVehicle(params, args.listen, args.send_to).run())


if __name__ == "__main__":
    main()
