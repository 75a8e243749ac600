"""Record real ArduCopter SITL's response to GUIDED setpoints as small CSV fixtures.

Development-machine tool (CI cannot build SITL): start an ArduCopter SITL instance on loopback
(see docs/simulator.md, "Calibration against ArduCopter SITL"), then

    python scripts/record_sitl_traces.py --url udpin://127.0.0.1:14550 --setting default
    python scripts/record_sitl_traces.py --url udpin://127.0.0.1:14550 --setting gentle

It connects through the real mavsdk (asyncio), asks for LOCAL_POSITION_NED at 50 Hz, flies the
manoeuvres of issue 8 in GUIDED (velocity steps 0→2, 2→0, a reversal, a 90° turn, a rotating
velocity, a 10 m position step, hold() = BRAKE from 2 m/s, takeoff to 5 m, land, a goto, and a
replay of the service's own velocity setpoints from a crossing flight log) and writes one CSV per
manoeuvre to ``tests/data/ardupilot/<setting>-<trace>.csv``.

Time is the FCU's own (``time_boot_ms`` of LOCAL_POSITION_NED), not the wall clock: the machine is
shared and loaded. A command's FCU time is the newest sample's FCU time plus the wall time since
that sample arrived (loopback delivery is ~1 ms). Rows are at the 20 Hz command ticks: the command
in force from that instant, and the state linearly interpolated from the 50 Hz samples. The
header (``#`` lines) carries the firmware version and the FCU parameters the model is mapped from.
"""

from __future__ import annotations

import argparse
import asyncio
import bisect
import csv
import json
import math
import time
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.info import InfoAsync
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync, MavlinkMessage
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw, VelocityNedYaw
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode as TelemetryFlightMode
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from mapof_service.vehicle import mavsdk_modes
from mapof_service.vehicle.protocol import FlightMode

TICK_S = 0.05
"""Command period and fixture row period, s (20 Hz, the service's loop rate)."""
LOCAL_POSITION_NED_ID = 32
"""MAVLink message id of LOCAL_POSITION_NED."""
SAMPLE_RATE_HZ = 50.0
"""Requested LOCAL_POSITION_NED rate, Hz."""
CRUISE_UP_M = 5.0
"""Height the manoeuvres are flown at, m."""
RECORDED_PARAMS = (
    "WPNAV_SPEED",
    "WPNAV_ACCEL",
    "WPNAV_SPEED_UP",
    "WPNAV_SPEED_DN",
    "WPNAV_ACCEL_Z",
    "WPNAV_JERK",
    "PSC_JERK_XY",
    "PSC_JERK_Z",
    "PSC_POSXY_P",
    "PSC_VELXY_P",
    "PSC_POSZ_P",
    "ATC_ACCEL_R_MAX",
    "ATC_ACCEL_P_MAX",
    "GUID_TIMEOUT",
    "LAND_SPEED",
    "WP_SPD",
    "WP_ACC",
    "PSC_JERK_NE",
)
"""FCU parameters written into each fixture header (those the FCU has)."""
SETTINGS: dict[str, dict[str, float]] = {
    "default": {},
    "gentle": {"WPNAV_ACCEL": 150.0, "PSC_JERK_XY": 3.0},
}
"""Parameter settings to record at: ArduCopter's defaults and a gentler acceleration/jerk pair
(the two parameters the speed bound and the model take from the FCU)."""
FIELDS = (
    "t_s",
    "cmd",
    "cmd_e_m",
    "cmd_n_m",
    "cmd_u_m",
    "cmd_ve_m_s",
    "cmd_vn_m_s",
    "cmd_vu_m_s",
    "e_m",
    "n_m",
    "u_m",
    "ve_m_s",
    "vn_m_s",
    "vu_m_s",
)
"""CSV columns: FCU time from the trace start, the command in force, the flown state (ENU)."""


@dataclass(frozen=True, slots=True)
class Sample:
    """One LOCAL_POSITION_NED, converted to east/north/up."""

    fcu_s: float
    """FCU time since boot, s."""
    received_s: float
    """Local monotonic time of arrival, s."""
    e_m: float
    n_m: float
    u_m: float
    ve_m_s: float
    vn_m_s: float
    vu_m_s: float


@dataclass(frozen=True, slots=True)
class Command:
    """What the vehicle was asked to do from ``fcu_s`` on (ENU; NaN where unused)."""

    fcu_s: float
    kind: str
    """velocity | position | brake | land | takeoff | goto."""
    e_m: float = math.nan
    n_m: float = math.nan
    u_m: float = math.nan
    ve_m_s: float = math.nan
    vn_m_s: float = math.nan
    vu_m_s: float = math.nan


@dataclass(slots=True)
class Recorder:
    """The MAVSDK plugins, the sample stream and the commands of the current trace."""

    telemetry: TelemetryAsync
    action: ActionAsync
    offboard: OffboardAsync
    param: ParamAsync
    mavlink: MavlinkDirectAsync
    info: InfoAsync
    system_id: int
    samples: list[Sample] = field(default_factory=list)
    commands: list[Command] = field(default_factory=list)
    heading_deg: float = 0.0

    def latest(self) -> Sample:
        """The newest sample (raises if none arrived yet)."""
        if not self.samples:
            raise RuntimeError("no LOCAL_POSITION_NED received yet")
        return self.samples[-1]

    def fcu_now_s(self) -> float:
        """The FCU's time now, s: newest sample's FCU time + wall time since it arrived."""
        last = self.latest()
        return last.fcu_s + (time.monotonic() - last.received_s)

    def note(self, kind: str, **fields: float) -> None:
        """Record that ``kind`` is in force from now."""
        self.commands.append(Command(self.fcu_now_s(), kind, **fields))


async def _sample_stream(recorder: Recorder) -> None:
    async for message in recorder.mavlink.subscribe_message("LOCAL_POSITION_NED"):
        fields = json.loads(message.fields_json)
        recorder.samples.append(
            Sample(
                fcu_s=float(fields["time_boot_ms"]) / 1000.0,
                received_s=time.monotonic(),
                e_m=float(fields["y"]),
                n_m=float(fields["x"]),
                u_m=-float(fields["z"]),
                ve_m_s=float(fields["vy"]),
                vn_m_s=float(fields["vx"]),
                vu_m_s=-float(fields["vz"]),
            )
        )


async def _command_long(recorder: Recorder, fields_json: str) -> int:
    ack = await recorder.mavlink.send_command(
        MavlinkMessage("COMMAND_LONG", 0, 0, recorder.system_id, 1, fields_json)
    )
    result, _ = mavsdk_modes.ack_result(getattr(ack, "fields_json", ""))
    return result


async def _set_mode(recorder: Recorder, mode: FlightMode, armed: bool) -> None:
    fields = mavsdk_modes.set_mode_command_fields(
        mode, armed=armed, target_system=recorder.system_id, target_component=1
    )
    result = await _command_long(recorder, fields)
    if result != 0:
        raise RuntimeError(f"DO_SET_MODE {mode} refused: MAV_RESULT {result}")


async def _ticks(seconds: float) -> Any:
    """Yield the tick index every TICK_S for ``seconds`` (wall clock, drift-free)."""
    start = time.monotonic()
    for index in range(round(seconds / TICK_S)):
        delay = start + index * TICK_S - time.monotonic()
        if delay > 0:
            await asyncio.sleep(delay)
        yield index


async def _stream_velocity(
    recorder: Recorder, seconds: float, velocity: Callable[[float], tuple[float, float]]
) -> None:
    """Send velocity setpoints (east, north of the elapsed time, s) at 20 Hz for ``seconds``."""
    async for index in _ticks(seconds):
        ve, vn = velocity(index * TICK_S)
        recorder.note("velocity", ve_m_s=ve, vn_m_s=vn, vu_m_s=0.0)
        await recorder.offboard.set_velocity_ned(VelocityNedYaw(vn, ve, 0.0, recorder.heading_deg))


async def _stream_position(recorder: Recorder, seconds: float, e_m: float, n_m: float) -> None:
    async for _ in _ticks(seconds):
        recorder.note("position", e_m=e_m, n_m=n_m, u_m=CRUISE_UP_M)
        await recorder.offboard.set_position_ned(
            PositionNedYaw(n_m, e_m, -CRUISE_UP_M, recorder.heading_deg)
        )


async def _wait_ticks(recorder: Recorder, seconds: float, kind: str, **fields: float) -> None:
    """Note ``kind`` every tick for ``seconds`` (a mode flying on its own: brake, land …)."""
    async for _ in _ticks(seconds):
        recorder.note(kind, **fields)


async def _start_offboard(recorder: Recorder) -> None:
    here = recorder.latest()
    await recorder.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, recorder.heading_deg))
    await recorder.offboard.start()
    await _stream_position(recorder, 0.0, here.e_m, here.n_m)


async def _settle(recorder: Recorder, seconds: float = 8.0) -> None:
    """Hold position here (GUIDED position target) until the vehicle is still."""
    here = recorder.latest()
    await _stream_position(recorder, seconds, here.e_m, here.n_m)


# ----------------------------------------------------------------- the manoeuvres
async def trace_takeoff(recorder: Recorder) -> None:
    """Arm in GUIDED and take off to 5 m."""
    deadline = time.monotonic() + 180.0
    while True:
        # MAVSDK switches to BRAKE before arming when *its* view of the mode is LAND/RTL/AUTO
        # (notes §2): set GUIDED and wait until its telemetry shows it.
        await _set_mode(recorder, FlightMode.GUIDED, armed=False)
        while (await recorder.telemetry.flight_mode()) != TelemetryFlightMode.OFFBOARD:  # noqa: ASYNC110 - a getter
            await asyncio.sleep(0.2)
        try:
            await recorder.action.arm()
            break
        except Exception as exc:
            if time.monotonic() > deadline:
                raise RuntimeError("could not arm within 180 s") from exc
            await asyncio.sleep(2.0)
    await recorder.action.set_takeoff_altitude(CRUISE_UP_M)
    recorder.commands.clear()
    await _wait_ticks(recorder, 1.0, "ground")
    here = recorder.latest()
    await recorder.action.takeoff()
    await _wait_ticks(recorder, 9.0, "takeoff", e_m=here.e_m, n_m=here.n_m, u_m=CRUISE_UP_M)


async def trace_velocity_step_up(recorder: Recorder) -> None:
    """Hover, then 0 → 2 m/s north."""
    await _stream_velocity(recorder, 1.0, lambda t: (0.0, 0.0))
    await _stream_velocity(recorder, 7.0, lambda t: (0.0, 2.0))


async def trace_velocity_step_down(recorder: Recorder) -> None:
    """2 m/s north (steady), then 2 → 0."""
    await _stream_velocity(recorder, 5.0, lambda t: (0.0, 2.0))
    await _stream_velocity(recorder, 6.0, lambda t: (0.0, 0.0))


async def trace_velocity_reversal(recorder: Recorder) -> None:
    """From 2 m/s south to 2 m/s north, then stop."""
    await _stream_velocity(recorder, 5.0, lambda t: (0.0, -2.0))
    await _stream_velocity(recorder, 8.0, lambda t: (0.0, 2.0))
    await _stream_velocity(recorder, 5.0, lambda t: (0.0, 0.0))


async def trace_turn_90(recorder: Recorder) -> None:
    """2 m/s north, then 2 m/s east (a 90° turn at speed), then stop."""
    await _stream_velocity(recorder, 5.0, lambda t: (0.0, 2.0))
    await _stream_velocity(recorder, 7.0, lambda t: (2.0, 0.0))
    await _stream_velocity(recorder, 4.0, lambda t: (0.0, 0.0))


ROTATION_RATE_RAD_S = 0.3
"""Turn rate of the rotating-velocity trace, rad/s (17°/s: a 6.7 m radius at 2 m/s)."""


async def trace_rotating_velocity(recorder: Recorder) -> None:
    """2 m/s whose direction turns at 0.3 rad/s for 20 s (a circle-like path), then stop."""
    await _stream_velocity(recorder, 4.0, lambda t: (0.0, 2.0))
    await _stream_velocity(
        recorder,
        20.0,
        lambda t: (
            2.0 * math.sin(ROTATION_RATE_RAD_S * t),
            2.0 * math.cos(ROTATION_RATE_RAD_S * t),
        ),
    )
    await _stream_velocity(recorder, 4.0, lambda t: (0.0, 0.0))


async def trace_position_step(recorder: Recorder) -> None:
    """A position target 10 m east of the hover point."""
    here = recorder.latest()
    await _stream_position(recorder, 1.0, here.e_m, here.n_m)
    await _stream_position(recorder, 14.0, here.e_m + 10.0, here.n_m)


async def trace_brake(recorder: Recorder) -> None:
    """2 m/s north, then MAVSDK hold() (BRAKE) for 8 s."""
    await _stream_velocity(recorder, 5.0, lambda t: (0.0, 2.0))
    recorder.note("brake")
    await recorder.action.hold()
    await _wait_ticks(recorder, 8.0, "brake")
    await _start_offboard(recorder)


async def trace_goto(recorder: Recorder) -> None:
    """goto_location 15 m north-west of the hover point (DO_REPOSITION)."""
    here = recorder.latest()
    await _stream_position(recorder, 1.0, here.e_m, here.n_m)
    position = await _first(recorder.telemetry.subscribe_position())
    d_north, d_east = 12.0, -9.0
    lat = position.latitude_deg + math.degrees(d_north / 6_378_137.0)
    lon = position.longitude_deg + math.degrees(
        d_east / (6_378_137.0 * math.cos(math.radians(position.latitude_deg)))
    )
    target = {"e_m": here.e_m + d_east, "n_m": here.n_m + d_north, "u_m": CRUISE_UP_M}
    # MAVSDK re-sends the last offboard setpoint every 50 ms, which would override the
    # DO_REPOSITION target: stop the stream (BRAKE) and let goto_location switch to GUIDED.
    await recorder.offboard.stop()
    recorder.note("goto", **target)
    await recorder.action.goto_location(
        lat, lon, position.absolute_altitude_m - position.relative_altitude_m + CRUISE_UP_M, 0.0
    )
    await _wait_ticks(recorder, 14.0, "goto", **target)
    await _start_offboard(recorder)


async def trace_land(recorder: Recorder) -> None:
    """land() from 5 m, until on the ground."""
    await _settle(recorder, 1.0)
    here = recorder.latest()
    recorder.note("land", e_m=here.e_m, n_m=here.n_m, u_m=0.0)
    await recorder.action.land()
    await _wait_ticks(recorder, 14.0, "land", e_m=here.e_m, n_m=here.n_m, u_m=0.0)


def _load_crossing_setpoints(log: Path, seconds: float) -> list[tuple[float, float, float]]:
    """(t from the first, east, north) of the velocity setpoints in a flight-recorder log."""
    points: list[tuple[float, float, float]] = []
    for line in log.read_text().splitlines():
        record = json.loads(line)
        setpoint = record.get("setpoint") if record.get("type") == "tick" else None
        if not setpoint or setpoint.get("kind") != "velocity":
            continue
        points.append(
            (float(record["t_s"]), float(setpoint["east_m_s"]), float(setpoint["north_m_s"]))
        )
    if not points:
        raise SystemExit(f"{log}: no velocity setpoints in tick records")
    start = points[0][0]
    return [(t - start, e, n) for t, e, n in points if t - start <= seconds]


def make_trace_crossing(log: Path) -> Callable[[Recorder], Awaitable[None]]:
    """The service's own velocity setpoints from ``log``, replayed on their own time base."""
    setpoints = _load_crossing_setpoints(log, 40.0)
    times = [t for t, _, _ in setpoints]

    def velocity(t: float) -> tuple[float, float]:
        index = max(0, bisect.bisect_right(times, t) - 1)
        return setpoints[index][1], setpoints[index][2]

    async def trace_crossing(recorder: Recorder) -> None:
        await _stream_velocity(recorder, 1.0, lambda t: (0.0, 0.0))
        await _stream_velocity(recorder, times[-1] + TICK_S, velocity)
        await _stream_velocity(recorder, 4.0, lambda t: (0.0, 0.0))

    return trace_crossing


async def _first(generator: Any) -> Any:
    async for item in generator:
        await generator.aclose()
        return item
    raise RuntimeError("stream ended")


# ----------------------------------------------------------------- output
def _interpolate(samples: Sequence[Sample], fcu_s: float) -> tuple[float, ...]:
    times = [s.fcu_s for s in samples]
    index = bisect.bisect_left(times, fcu_s)
    if index <= 0:
        index = 1
    index = min(index, len(samples) - 1)
    before, after = samples[index - 1], samples[index]
    span = after.fcu_s - before.fcu_s
    weight = 0.0 if span <= 0 else min(1.0, max(0.0, (fcu_s - before.fcu_s) / span))
    names = ("e_m", "n_m", "u_m", "ve_m_s", "vn_m_s", "vu_m_s")
    return tuple(
        getattr(before, n) + weight * (getattr(after, n) - getattr(before, n)) for n in names
    )


def write_fixture(
    path: Path,
    name: str,
    header: dict[str, str],
    commands: Sequence[Command],
    samples: Sequence[Sample],
) -> int:
    """Write one trace's CSV (rows at the command ticks); return the number of rows."""
    unique = sorted({s.fcu_s: s for s in samples}.values(), key=lambda s: s.fcu_s)
    rows = [c for c in commands if unique[0].fcu_s <= c.fcu_s <= unique[-1].fcu_s]
    start = rows[0].fcu_s
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as handle:
        handle.write(f"# trace: {name}\n")
        for key, value in header.items():
            handle.write(f"# {key}: {value}\n")
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(FIELDS)
        for command in rows:
            state = _interpolate(unique, command.fcu_s)
            values = [
                command.e_m,
                command.n_m,
                command.u_m,
                command.ve_m_s,
                command.vn_m_s,
                command.vu_m_s,
            ]
            writer.writerow(
                [f"{command.fcu_s - start:.3f}", command.kind]
                + ["" if math.isnan(v) else f"{v:.3f}" for v in values]
                + [f"{v:.3f}" for v in state]
            )
    return len(rows)


MAV_CMD_DO_SEND_BANNER = 42428
"""ArduPilot's command to re-send its version banner as STATUSTEXT (ardupilotmega.xml)."""


async def _firmware_banner(recorder: Recorder, timeout_s: float = 5.0) -> str | None:
    """ArduPilot's own version line (e.g. ``ArduCopter V4.7.0-dev (2598e9d4)``), or None.

    MAVSDK's ``Info.get_version`` gives the numbers but mangles the git hash, so ask the
    firmware to send its banner again and read the STATUSTEXT.
    """

    async def wait_banner() -> str | None:
        async for message in recorder.mavlink.subscribe_message("STATUSTEXT"):
            text = str(json.loads(message.fields_json).get("text", ""))
            if text.startswith("Ardu") and " V" in text:
                return text
        return None

    waiter = asyncio.create_task(wait_banner())
    await asyncio.sleep(0.2)
    fields = json.dumps(
        {
            "target_system": recorder.system_id,
            "target_component": 1,
            "command": MAV_CMD_DO_SEND_BANNER,
            "confirmation": 0,
            **{f"param{i}": 0.0 for i in range(1, 8)},
        }
    )
    await recorder.mavlink.send_command(
        MavlinkMessage("COMMAND_LONG", 0, 0, recorder.system_id, 1, fields)
    )
    try:
        return await asyncio.wait_for(waiter, timeout_s)
    except TimeoutError:
        return None


async def _read_params(recorder: Recorder) -> dict[str, float]:
    every = await recorder.param.get_all_params()
    values: dict[str, float] = {p.name: float(p.value) for p in every.float_params}
    values.update({p.name: float(p.value) for p in every.int_params})
    return {name: values[name] for name in RECORDED_PARAMS if name in values}


async def _set_params(recorder: Recorder, wanted: dict[str, float]) -> None:
    for name, value in wanted.items():
        await recorder.param.set_param_float(name, value)


async def record(args: argparse.Namespace) -> None:
    """Connect, set the parameters of ``args.setting``, fly every trace, write the fixtures."""
    configuration = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
    async with Mavsdk(configuration) as sdk:
        await sdk.add_any_connection(args.url)
        system = await sdk.first_autopilot(timeout_s=30.0)
        if system is None:
            raise SystemExit(f"no autopilot on {args.url}")
        recorder = Recorder(
            telemetry=TelemetryAsync(system),
            action=ActionAsync(system),
            offboard=OffboardAsync(system),
            param=ParamAsync(system),
            mavlink=MavlinkDirectAsync(system),
            info=InfoAsync(system),
            system_id=args.sysid,
        )
        await recorder.telemetry.set_rate_position(10.0)
        sampler = asyncio.create_task(_sample_stream(recorder))
        try:
            await _command_long(
                recorder,
                mavsdk_modes.message_interval_command_fields(
                    LOCAL_POSITION_NED_ID,
                    SAMPLE_RATE_HZ,
                    target_system=args.sysid,
                    target_component=1,
                ),
            )
            while not recorder.samples:  # noqa: ASYNC110 - polling a list filled by a task
                await asyncio.sleep(0.1)
            originals = await _read_params(recorder)
            restore = {k: originals[k] for k in SETTINGS[args.setting] if k in originals}
            await _set_params(recorder, SETTINGS[args.setting])
            params = await _read_params(recorder)
            banner = await _firmware_banner(recorder)
            if banner is None:
                version = await recorder.info.get_version()
                banner = (
                    f"ArduCopter V{version.flight_sw_major}.{version.flight_sw_minor}."
                    f"{version.flight_sw_patch}"
                )
            # "ArduCopter V4.7.0-dev (2598e9d4)" -> "ArduCopter 4.7.0-dev (git 2598e9d4)"
            firmware = banner.replace(" V", " ", 1).replace(" (", " (git ", 1) + ", SITL quad"
            header = {
                "firmware": firmware,
                "setting": args.setting,
                "params": " ".join(f"{k}={v:g}" for k, v in sorted(params.items())),
                "frame": "ENU m and m/s from the EKF origin; t_s = FCU time (time_boot_ms)",
                "recorded_by": "scripts/record_sitl_traces.py via mavsdk (GUIDED)",
            }
            traces: list[tuple[str, Callable[[Recorder], Awaitable[None]]]] = [
                ("takeoff", trace_takeoff),
                ("velocity_step_up", trace_velocity_step_up),
                ("velocity_step_down", trace_velocity_step_down),
                ("velocity_reversal", trace_velocity_reversal),
                ("turn_90", trace_turn_90),
                ("rotating_velocity", trace_rotating_velocity),
                ("position_step", trace_position_step),
                ("brake", trace_brake),
                ("goto", trace_goto),
            ]
            if args.crossing_log is not None:
                traces.append(("crossing", make_trace_crossing(args.crossing_log)))
            traces.append(("land", trace_land))
            wanted = set(args.traces or [name for name, _ in traces])
            for name, trace in traces:
                if name not in wanted and name not in ("takeoff", "land"):
                    continue
                recorder.commands.clear()
                first_sample = len(recorder.samples)
                await trace(recorder)
                if name == "takeoff":
                    recorder.heading_deg = (await recorder.telemetry.heading()).heading_deg
                    await _start_offboard(recorder)
                    first_sample = 0
                commands = list(recorder.commands)
                samples = recorder.samples[max(0, first_sample - 100) :]
                path = args.out / f"{args.setting}-{name}.csv"
                if name in wanted:
                    count = write_fixture(path, name, header, commands, samples)
                    print(f"{path}: {count} rows", flush=True)
                if name not in ("takeoff", "land"):
                    await _settle(recorder)
            await _set_params(recorder, restore)  # back to what the FCU had
        finally:
            sampler.cancel()


def main(argv: Sequence[str] | None = None) -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="udpin://127.0.0.1:14550", help="MAVSDK connection URL")
    parser.add_argument("--sysid", type=int, default=1, help="the vehicle's MAVLink system id")
    parser.add_argument("--setting", choices=sorted(SETTINGS), default="default")
    parser.add_argument("--out", type=Path, default=Path("tests/data/ardupilot"))
    parser.add_argument(
        "--crossing-log", type=Path, default=None, help="flight-recorder JSONL to replay"
    )
    parser.add_argument("--traces", nargs="*", help="only these traces (takeoff/land always fly)")
    asyncio.run(record(parser.parse_args(argv)))


if __name__ == "__main__":
    main()
