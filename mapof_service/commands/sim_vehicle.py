"""``mapof-service sim-vehicle``: run one or more simulated ArduCopters on loopback UDP.

Instance ``k`` (0-based) sends to ``127.0.0.1:<port + k>`` with MAVLink system id
``<system-id + k>``; connect MAVSDK with ``udpin://127.0.0.1:<port + k>`` (with ``--transport
tcp`` the instance listens on that port instead: ``tcpout://127.0.0.1:<port + k>``).

Faults can be scheduled on the command line (``--silence 20:5`` = silence the link 20 s after
start for 5 s) or typed on standard input with ``--control-stdin`` (``help`` lists them).
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import FrameType
from typing import TYPE_CHECKING, TextIO

if TYPE_CHECKING:
    from mapof_service.vehicle.sim import CopterSimulator

HELP = "Run simulated ArduCopter vehicles (MAVLink over UDP on 127.0.0.1) for MAVSDK."

_LOG = logging.getLogger(__name__)

CONTROL_HELP = """\
commands (prefix with 'K:' to address instance K only, e.g. '1:mode LAND'):
  silence SECONDS           send nothing and ignore input for SECONDS
  downlink SECONDS          vehicle->companion only: send nothing (input still arrives)
  uplink SECONDS            companion->vehicle only: ignore input (telemetry still flows)
  loss SECONDS DOWN UP      drop messages at random (probabilities, e.g. 0.3 0.3; seeded)
  latency SECONDS DELAY     delay every message both ways by DELAY s (e.g. 0.5)
  reboot DOWN ground|air    FCU reboot: link dead DOWN s, back disarmed on the ground / airborne
  gps-loss SECONDS          no GPS fix: the EKF failsafe follows (FS_EKF_ACTION, LAND default)
  ack-delay SECONDS         delay every COMMAND_ACK
  drop-acks on|off          drop every COMMAND_ACK (commands still execute)
  refuse MODES|all|none     refuse mode changes into MODES (comma-separated names)
  mode MODE [REASON...]     external mode change (pilot/failsafe): 'mode RTL Battery low'
  glitch EAST NORTH SECONDS GPS glitch: shift the position estimate by (EAST, NORTH) m
  status                    print one status line per instance
  help                      this text
  quit                      stop all simulators and exit"""


#: Control-line faults and how many arguments each takes.
CONTROL_FAULT_ARITY = {
    "downlink": 1,
    "uplink": 1,
    "gps-loss": 1,
    "loss": 3,
    "latency": 2,
    "reboot": 2,
}


#: The scheduled one-way/loss/latency/reboot/GPS faults: option, argument count, metavar, help.
SCHEDULED_ONE_WAY_FAULTS = (
    (
        "downlink-silence",
        1,
        "AT:SECONDS",
        "vehicle->companion silent at AT s for SECONDS (uplink still arrives)",
    ),
    (
        "uplink-silence",
        1,
        "AT:SECONDS",
        "companion->vehicle dropped at AT s for SECONDS (telemetry still flows)",
    ),
    (
        "loss",
        3,
        "AT:SECONDS:DOWN:UP",
        "random loss at AT s for SECONDS, probabilities per direction (seeded by --seed)",
    ),
    (
        "latency",
        2,
        "AT:SECONDS:DELAY",
        "latency spike at AT s for SECONDS: every message DELAY s late, both ways",
    ),
    (
        "reboot",
        2,
        "AT:DOWN:ground|air",
        "FCU reboot at AT s: link dead DOWN s, back disarmed on the ground or airborne",
    ),
    (
        "gps-loss",
        1,
        "AT:SECONDS",
        "GPS lost at AT s for SECONDS (EKF failsafe: LAND by default, FS_EKF_ACTION)",
    ),
)


def _floats(text: str, count: int, option: str) -> list[float]:
    parts = text.split(",") if "," in text else text.split(":")
    if len(parts) != count:
        raise argparse.ArgumentTypeError(
            f"{option} expects {count} numbers separated by ',' or ':', got {text!r}"
        )
    try:
        return [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{option}: not a number in {text!r}") from None


@dataclass(frozen=True, slots=True)
class ScheduledFault:
    """A fault to inject ``at_s`` seconds after start: ``kind`` with its arguments."""

    at_s: float
    kind: str
    args: tuple[str, ...]


def _fault_parser(kind: str, count: int) -> Callable[[str], ScheduledFault]:
    def parse(text: str) -> ScheduledFault:
        parts = text.split(":")
        if len(parts) != count + 1:
            raise argparse.ArgumentTypeError(
                f"--{kind} expects AT:{':'.join(['ARG'] * count)}, got {text!r}"
            )
        try:
            at_s = float(parts[0])
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"--{kind}: start time {parts[0]!r} is not a number"
            ) from None
        if at_s < 0:
            raise argparse.ArgumentTypeError(f"--{kind}: start time must be >= 0, got {at_s}")
        return ScheduledFault(at_s, kind, tuple(parts[1:]))

    return parse


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the sim-vehicle arguments."""
    group = parser.add_argument_group("vehicles")
    group.add_argument("--instances", type=int, default=1, help="number of copters (default 1)")
    group.add_argument("--port", type=int, default=14540, help="port of instance 0 (default 14540)")
    group.add_argument(
        "--transport",
        choices=("udp", "tcp"),
        default="udp",
        help="udp: send to the port (MAVSDK udpin://); tcp: listen on it (MAVSDK tcpout://)",
    )
    group.add_argument(
        "--system-id", type=int, default=1, help="MAVLink system id of instance 0 (default 1)"
    )
    group.add_argument(
        "--home",
        type=lambda t: _floats(t, 3, "--home"),
        default=None,
        metavar="LAT,LON,ALT",
        help="reference point: latitude, longitude (deg), ground altitude AMSL (m)",
    )
    group.add_argument(
        "--start",
        type=lambda t: _floats(t, 2, "--start"),
        action="append",
        default=None,
        metavar="EAST,NORTH",
        help="boot position of the next instance, m from the reference (repeat per instance; "
        "instances without one stand 5 m apart along east)",
    )
    group.add_argument(
        "--ready-after", type=float, default=5.0, help="seconds until armable (default 5)"
    )
    group.add_argument(
        "--position-after",
        type=float,
        default=None,
        help="seconds until position and home (default: = --ready-after; ArduCopter ~20 of 40)",
    )
    group.add_argument(
        "--armable-after",
        type=float,
        default=None,
        help=(
            "seconds until SYS_STATUS says armable while GUIDED arming still waits for the EKF "
            "at --ready-after (default: = --ready-after; SITL: ~10 s earlier)"
        ),
    )
    group.add_argument("--speed-limit", type=float, default=10.0, help="WPNAV_SPEED, m/s")
    group.add_argument("--accel-limit", type=float, default=2.5, help="WPNAV_ACCEL, m/s²")
    group.add_argument("--gps-cep", type=float, default=0.0, help="GPS error CEP, m")
    group.add_argument("--wind-gust", type=float, default=0.0, help="gust std. dev., m/s")
    group.add_argument("--seed", type=int, default=0, help="random seed (instance k: seed + k)")
    group.add_argument(
        "--battery-drain", type=float, default=2.0, help="battery drain, %% per minute armed"
    )
    group.add_argument("--rate-hz", type=float, default=100.0, help="physics rate, Hz")
    group.add_argument(
        "--position-rate",
        type=float,
        default=10.0,
        metavar="HZ",
        help="GLOBAL_POSITION_INT and LOCAL_POSITION_NED before any SET_MESSAGE_INTERVAL, as the "
        "port's SRn_POSITION would send them (default 10; 0 = stock ArduPilot: only when asked)",
    )
    group.add_argument(
        "--status-rate",
        type=float,
        default=2.0,
        metavar="HZ",
        help="SYS_STATUS, EXTENDED_SYS_STATE, BATTERY_STATUS, GPS_RAW_INT and ATTITUDE before any "
        "SET_MESSAGE_INTERVAL (default 2; 0 = only when asked)",
    )
    group.add_argument(
        "--param-generation",
        choices=("both", "4.6", "4.7"),
        default="both",
        help="which ArduPilot parameter names exist (default both)",
    )
    group.add_argument(
        "--duration", type=float, default=0.0, help="stop after this many seconds (0 = never)"
    )
    group.add_argument(
        "--status-period", type=float, default=5.0, help="status line period, s (0 = off)"
    )
    faults = parser.add_argument_group("fault injection (applied to every instance)")
    faults.add_argument(
        "--silence",
        type=_fault_parser("silence", 1),
        action="append",
        default=[],
        metavar="AT:SECONDS",
        help="silence the link at AT s for SECONDS",
    )
    for name, arity, metavar, text in SCHEDULED_ONE_WAY_FAULTS:
        faults.add_argument(
            f"--{name}",
            type=_fault_parser(name, arity),
            action="append",
            default=[],
            metavar=metavar,
            help=text,
        )
    faults.add_argument(
        "--force-mode",
        type=_fault_parser("force-mode", 1),
        action="append",
        default=[],
        metavar="AT:MODE",
        help="external mode change at AT s (e.g. 30:RTL)",
    )
    faults.add_argument(
        "--gps-glitch",
        type=_fault_parser("gps-glitch", 3),
        action="append",
        default=[],
        metavar="AT:EAST:NORTH:SECONDS",
        help="GPS glitch at AT s",
    )
    faults.add_argument("--ack-delay", type=float, default=0.0, help="delay every ack, s")
    faults.add_argument("--drop-acks", action="store_true", help="never send COMMAND_ACK")
    faults.add_argument(
        "--refuse-modes", default="", metavar="MODES|all", help="refuse mode changes into MODES"
    )
    faults.add_argument(
        "--control-stdin", action="store_true", help="read fault commands from standard input"
    )


def _build(args: argparse.Namespace) -> list[CopterSimulator]:
    from mapof_service.vehicle.sim import CopterSimulator, SimulatorConfig

    if not 1 <= args.instances <= 64:
        raise ValueError(f"--instances must be 1-64, got {args.instances}")
    starts: list[list[float]] = args.start or []
    if len(starts) > args.instances:
        raise ValueError(f"--start given {len(starts)} times for {args.instances} instance(s)")
    simulators = []
    for index in range(args.instances):
        east, north = starts[index] if index < len(starts) else (5.0 * index, 0.0)
        fields: dict[str, object] = {
            "system_id": args.system_id + index,
            "udp_port": args.port + index,
            "transport": args.transport,
            "start_east_m": east,
            "start_north_m": north,
            "ready_after_s": args.ready_after,
            "position_after_s": args.position_after,
            "armable_after_s": args.armable_after,
            "speed_limit_m_s": args.speed_limit,
            "accel_limit_m_s2": args.accel_limit,
            "gps_cep_m": args.gps_cep,
            "wind_gust_m_s": args.wind_gust,
            "seed": args.seed + index,
            "battery_drain_percent_per_min": args.battery_drain,
            "rate_hz": args.rate_hz,
            "position_rate_hz": args.position_rate,
            "status_rate_hz": args.status_rate,
            "param_generation": args.param_generation,
            "ack_delay_s": args.ack_delay,
        }
        if args.home is not None:
            fields.update(
                home_lat_deg=args.home[0], home_lon_deg=args.home[1], home_alt_amsl_m=args.home[2]
            )
        simulators.append(CopterSimulator(SimulatorConfig.model_validate(fields)))
    return simulators


def _refuse(simulator: CopterSimulator, text: str) -> None:
    text = text.strip()
    if text.lower() == "all":
        simulator.refuse_mode_changes("all")
    elif text.lower() in ("", "none"):
        simulator.refuse_mode_changes(None)
    else:
        simulator.refuse_mode_changes([m for m in text.split(",") if m])


def _on_off(text: str) -> bool:
    lowered = text.strip().lower()
    if lowered in ("on", "1", "true", "yes"):
        return True
    if lowered in ("off", "0", "false", "no"):
        return False
    raise ValueError(f"expected on/off, got {text!r}")


def status_line(simulator: CopterSimulator) -> str:
    """One human-readable status line for ``simulator``."""
    snap = simulator.snapshot()
    flags = "".join(
        (
            " SILENT" if snap.link_silenced else "",
            " GLITCH" if snap.gps_glitch_active else "",
            "" if snap.ready else " NOT-READY",
        )
    )
    return (
        f"sysid {simulator.config.system_id} port {simulator.config.udp_port} "
        f"t={snap.time_s:6.1f}s {snap.mode:<9} {'ARMED' if snap.armed else 'disarmed'} "
        f"E{snap.east_m:+7.1f} N{snap.north_m:+7.1f} U{snap.up_m:5.1f} m "
        f"v={snap.horizontal_speed_m_s:4.1f} m/s batt {snap.battery_percent:5.1f}%{flags}"
    )


def apply_control(simulators: Sequence[CopterSimulator], line: str, out: TextIO) -> bool:
    """Execute one control line; returns False on ``quit``. Errors are printed, not raised."""
    line = line.strip()
    if not line or line.startswith("#"):
        return True
    targets = list(simulators)
    head, sep, rest = line.partition(":")
    if sep and head.strip().isdigit():
        index = int(head)
        if not 0 <= index < len(simulators):
            print(f"error: no instance {index} (0-{len(simulators) - 1})", file=out)
            return True
        targets = [simulators[index]]
        line = rest.strip()
    words = line.split()
    if not words:
        return True
    verb, params = words[0].lower(), words[1:]
    try:
        if verb == "quit":
            return False
        if verb == "help":
            print(CONTROL_HELP, file=out)
        elif verb == "status":
            for simulator in targets:
                print(status_line(simulator), file=out)
        elif verb == "silence" and len(params) == 1:
            for simulator in targets:
                simulator.silence_link(float(params[0]))
        elif verb in CONTROL_FAULT_ARITY and len(params) == CONTROL_FAULT_ARITY[verb]:
            for simulator in targets:
                _apply_fault_kind(simulator, verb, params)
        elif verb == "ack-delay" and len(params) == 1:
            for simulator in targets:
                simulator.set_ack_delay(float(params[0]))
        elif verb == "drop-acks" and len(params) == 1:
            for simulator in targets:
                simulator.drop_acks(_on_off(params[0]))
        elif verb == "refuse" and len(params) == 1:
            for simulator in targets:
                _refuse(simulator, params[0])
        elif verb == "mode" and params:
            reason = " ".join(params[1:]) or None
            for simulator in targets:
                simulator.force_mode(params[0], reason)
        elif verb == "glitch" and len(params) == 3:
            east, north, seconds = (float(p) for p in params)
            for simulator in targets:
                simulator.gps_glitch(east, north, seconds)
        else:
            print(f"error: cannot parse {line!r}; type 'help'", file=out)
    except ValueError as error:
        print(f"error: {error}", file=out)
    return True


def _reboot_airborne(text: str) -> bool:
    lowered = text.strip().lower()
    if lowered not in ("ground", "air"):
        raise ValueError(f"reboot: expected 'ground' or 'air', got {text!r}")
    return lowered == "air"


def _apply_fault_kind(simulator: CopterSimulator, kind: str, args: Sequence[str]) -> None:
    """Inject one one-way/loss/latency/reboot/GPS fault (control-line or scheduled spelling)."""
    if kind in ("downlink", "downlink-silence"):
        simulator.silence_downlink(float(args[0]))
    elif kind in ("uplink", "uplink-silence"):
        simulator.silence_uplink(float(args[0]))
    elif kind == "loss":
        simulator.set_loss(
            float(args[0]),
            downlink=float(args[1]),
            uplink=float(args[2]),
            seed=simulator.config.seed,
        )
    elif kind == "latency":
        simulator.latency_spike(float(args[0]), float(args[1]))
    elif kind == "reboot":
        simulator.reboot(float(args[0]), airborne=_reboot_airborne(args[1]))
    elif kind == "gps-loss":
        simulator.gps_loss(float(args[0]))
    else:
        raise ValueError(f"unknown fault {kind!r}")


def _check_fault(fault: ScheduledFault) -> None:
    """Raise ValueError naming the bad argument of a scheduled one-way/loss/reboot fault."""
    if fault.kind not in ONE_WAY_FAULTS:
        return
    numeric = fault.args[:1] if fault.kind == "reboot" else fault.args
    for text in numeric:
        value = float(text)
        if not (value >= 0.0 and value != float("inf")):
            raise ValueError(f"{text!r} must be a finite number >= 0")
    if fault.kind == "loss" and not all(0.0 <= float(p) <= 1.0 for p in fault.args[1:]):
        raise ValueError("loss probabilities must be in [0, 1]")
    if fault.kind == "reboot":
        _reboot_airborne(fault.args[1])


ONE_WAY_FAULTS = tuple(name for name, *_ in SCHEDULED_ONE_WAY_FAULTS)


def _apply_fault(simulators: Sequence[CopterSimulator], fault: ScheduledFault) -> None:
    _LOG.warning("injecting %s %s at %.1f s", fault.kind, ":".join(fault.args), fault.at_s)
    for simulator in simulators:
        if fault.kind in ONE_WAY_FAULTS:
            _apply_fault_kind(simulator, fault.kind, fault.args)
        elif fault.kind == "silence":
            simulator.silence_link(float(fault.args[0]))
        elif fault.kind == "force-mode":
            simulator.force_mode(fault.args[0])
        elif fault.kind == "gps-glitch":
            east, north, seconds = (float(a) for a in fault.args)
            simulator.gps_glitch(east, north, seconds)


def run(args: argparse.Namespace) -> int:
    """Start the simulators, inject the scheduled faults and run until stopped."""
    from mapof_service.extras import require_extra

    if not require_extra("sim", "sim-vehicle"):
        return 2
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    try:
        simulators = _build(args)
        for simulator in simulators:
            simulator.drop_acks(args.drop_acks)
            if args.refuse_modes:
                _refuse(simulator, args.refuse_modes)
    except ValueError as error:  # pydantic's ValidationError is a ValueError
        print(f"sim-vehicle: {error}", file=sys.stderr)
        return 2
    faults = sorted(
        args.silence
        + args.force_mode
        + args.gps_glitch
        + args.downlink_silence
        + args.uplink_silence
        + args.loss
        + args.latency
        + args.reboot
        + args.gps_loss,
        key=lambda f: f.at_s,
    )
    try:
        for fault in faults:  # bad values exit 2 now, not when the fault is due
            _check_fault(fault)
    except ValueError as error:
        print(
            f"sim-vehicle: --{fault.kind} {fault.at_s:g}:{':'.join(fault.args)}: {error}",
            file=sys.stderr,
        )
        return 2
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        del frame
        _LOG.info("signal %d: stopping", signum)
        stop.set()

    previous = signal.signal(signal.SIGTERM, on_signal)
    for simulator in simulators:
        simulator.start()
        print(
            f"simulated copter sysid {simulator.config.system_id}: {simulator.mavsdk_url}",
            flush=True,
        )
    if args.control_stdin:

        def read_stdin() -> None:
            for line in sys.stdin:
                if not apply_control(simulators, line, sys.stdout):
                    break
                sys.stdout.flush()
            stop.set()

        threading.Thread(target=read_stdin, name="sim-control", daemon=True).start()
    started = time.monotonic()
    next_status = started + args.status_period
    try:
        while not stop.is_set():
            now = time.monotonic()
            elapsed = now - started
            while faults and faults[0].at_s <= elapsed:
                try:
                    _apply_fault(simulators, faults.pop(0))
                except ValueError as error:
                    _LOG.error("fault injection failed: %s", error)
            if args.duration > 0 and elapsed >= args.duration:
                break
            if args.status_period > 0 and now >= next_status:
                next_status += args.status_period
                for simulator in simulators:
                    _LOG.info("%s", status_line(simulator))
            stop.wait(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        for simulator in simulators:
            simulator.stop()
        signal.signal(signal.SIGTERM, previous)
    return 0
