"""A MAVLink vehicle simulator: a PX4-speaking autopilot flying the simulator's river.

``python -m core.vehicle`` (and ``spar vehicle-sim``) run ``MavlinkVehicleSim``
(``core.vehicle.simulator``) in the foreground: faults are typed on stdin (``drop-link
S``, ``drain-battery PCT``, ``lose-gps``, ``refuse CMD``, ...), the first-person view can
be served as MJPEG, and every event it receives can be appended to a JSON-lines log.
"""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable
from typing import TextIO

from core.vehicle.config import SimSettings
from core.vehicle.simulator import MavlinkVehicleSim, SimEvent


def _apply_fault(sim: MavlinkVehicleSim, line: str) -> str:
    """One stdin fault command: ``drop-link S``, ``restore-link``, ``drain-battery PCT``,
    ``lose-gps``, ``regain-gps``, ``refuse CMD``, ``accept CMD``, ``pose``."""
    words = line.split()
    if not words:
        return ""
    verb, args = words[0], words[1:]
    actions: dict[str, Callable[[], object]] = {
        "drop-link": lambda: sim.drop_link(float(args[0])),
        "restore-link": sim.restore_link,
        "drain-battery": lambda: sim.drain_battery(float(args[0])),
        "lose-gps": lambda: sim.lose_gps(True),
        "regain-gps": lambda: sim.lose_gps(False),
        "refuse": lambda: sim.refuse(args[0]),
        "accept": lambda: sim.refuse(args[0], refused=False),
        "pose": lambda: None,
    }
    if verb not in actions:
        return f"unknown fault {verb!r}; one of: {', '.join(actions)}"
    try:
        actions[verb]()
    except (IndexError, ValueError) as exc:
        return f"{verb}: bad argument ({exc})"
    p = sim.pose
    where = f"x={p.x_m:.1f} y={p.y_m:.1f} z={p.z_m:.1f}"
    return f"ok {verb}; pose {where} mode={sim.mode} armed={sim.armed}"


class _TerminatedError(Exception):
    """SIGTERM arrived."""


def _terminate(*_: object) -> None:
    raise _TerminatedError


def main(argv: list[str] | None = None) -> int:
    """Run the simulator in the foreground until stdin closes, SIGTERM or Ctrl-C."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m core.vehicle", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--url", default="udpout:127.0.0.1:14540", help="pymavlink endpoint")
    parser.add_argument("--preset", default="medium")
    parser.add_argument("--river-seed", type=int, default=0)
    parser.add_argument("--ic-seed", type=int, default=0)
    parser.add_argument("--speed", type=float, default=12.0, help="max horizontal speed, m/s")
    parser.add_argument(
        "--video-port", type=int, default=0, help="serve the FPV as MJPEG on this port (0: off)"
    )
    parser.add_argument("--video-host", default="127.0.0.1", help="address of the FPV stream")
    parser.add_argument(
        "--no-stdin", action="store_true", help="no faults on stdin: run until SIGTERM / Ctrl-C"
    )
    parser.add_argument(
        "--log",
        default=None,
        help="append every command, mode change and new setpoint received to this file"
        " (JSON lines: kind, received_at, detail)",
    )
    args = parser.parse_args(argv)
    settings = SimSettings(
        preset=args.preset,
        river_seed=args.river_seed,
        ic_seed=args.ic_seed,
        max_speed_m_s=args.speed,
    )
    signal.signal(signal.SIGTERM, _terminate)  # interrupts a blocking stdin read too
    try:
        log_file = open(args.log, "a", buffering=1) if args.log else None  # noqa: SIM115
    except OSError as exc:
        parser.error(f"--log: cannot write {args.log}: {exc.strerror}")
    sim = MavlinkVehicleSim(args.url, settings)
    if log_file is not None:
        sim.on_event = lambda e: _log_line(log_file, e)
    with sim:
        stream = None
        if args.video_port:
            from core.vehicle.fpv_stream import FpvStreamServer

            stream = FpvStreamServer(
                lambda: sim.frame().rgb(), host=args.video_host, port=args.video_port
            ).start()
            print(f"FPV stream on {stream.url}", flush=True)
        print(
            f"vehicle simulator on {args.url}; faults on stdin (drop-link S, drain-battery PCT,"
            " lose-gps, refuse CMD, ...); Ctrl-C stops it",
            flush=True,
        )
        try:
            if args.no_stdin:
                while True:
                    time.sleep(3600)
            for line in sys.stdin:
                reply = _apply_fault(sim, line)
                if reply:
                    print(reply, flush=True)
            # stdin closed: whoever drove it (a terminal, a test) is gone; stop with it
            # rather than fly on as an orphan.
        except (KeyboardInterrupt, _TerminatedError):
            pass
        finally:
            if stream is not None:
                stream.stop()
            if log_file is not None:
                log_file.close()
    return 0


def _log_line(out: TextIO, event: SimEvent) -> None:
    """One received event as a JSON line, flushed at once (a reader follows the file)."""
    import json

    record = {"kind": event.kind, "received_at": event.received_at, "detail": event.detail}
    out.write(json.dumps(record) + "\n")
