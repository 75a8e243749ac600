"""A simulated fleet on loopback: copter simulators, one service process per drone, and a GCS.

:class:`DemoFleet` is an async context manager. Entering it

1. creates a fresh Ed25519 GCS key pair (drones get only the public key),
2. opens a :class:`~peers.gcs.GcsClient` that *listens* on ``tcp/127.0.0.1:<free port>``,
3. per drone: starts an in-process :class:`~mapof_service.vehicle.sim.CopterSimulator` (its own
   UDP port and system id, ArduCopter's default 10 m/s speed parameter untouched) -- or, with
   ``FleetOptions.autopilot``, a real ArduCopter SITL process (:mod:`.sitl`) -- writes a
   service config into the run folder and starts ``python -m mapof_service run --config FILE``
   as its own OS process (its own MAVSDK connection and Zenoh session; started through
   :mod:`mapof_service.demo.guard` so it is told to stop even if the demo is killed), which
   *connects* to the GCS and to the drones started before it; each start waits until the GCS
   sees the drone's liveliness token.

Leaving it always cleans up, also on errors and cancellation (Ctrl-C): SIGTERM to every service
(each runs its shutdown action while its simulator still runs), SIGKILL after a timeout, then the
simulators are stopped and the GCS session is closed. Zenoh multicast scouting is off everywhere.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Literal, Self

import yaml
from pydantic import ValidationError

from mapof_service.config import ServiceConfig
from mapof_service.core.frames import LocalFrame
from mapof_service.demo.scenario import DroneSpec, FleetScenario
from mapof_service.demo.sitl import SitlOptions, SitlVehicle
from mapof_service.vehicle.sim import CopterSimulator, SimulatorConfig
from mapof_service.vehicle.sim.testing import free_udp_port
from peers.gcs import CommandResult, GcsClient
from peers.signing import CommandSigner, write_keypair
from peers.testing import free_tcp_port, loopback_zenoh_config
from peers.wire import CommandVerb, MissionState, UavState

_log = logging.getLogger(__name__)

#: The package root's parent: put on the children's PYTHONPATH so they import this tree.
_SOURCE_ROOT = Path(__file__).resolve().parents[2]

#: How often fleet waits poll the GCS's view of the fleet, s.
POLL_PERIOD_S = 0.1


class FleetError(RuntimeError):
    """The fleet could not be started or did not reach an expected state (message says why)."""


class FleetConfigError(FleetError):
    """The scenario leads to a service config the service refuses (nothing was started)."""


@dataclass(frozen=True, slots=True)
class FleetOptions:
    """Knobs of a fleet run (defaults: the demo's)."""

    ready_after_s: float = 2.0
    """Simulator boot time until the EKF uses GPS and GUIDED arming works, s (ArduCopter ~40 s).

    Like ArduCopter, the simulators report a position from a quarter of it and SYS_STATUS says
    armable from half of it (unless ``sim_overrides`` sets ``position_after_s`` /
    ``armable_after_s``): the services must wait for the EKF, not for MAVSDK's health."""
    output_mode: Literal["velocity", "position", "goto"] = "velocity"
    """The services' output mode (docs/service.md)."""
    shutdown_action: Literal["hold", "land"] = "land"
    """What a service commands on SIGTERM while airborne."""
    service_overrides: Mapping[str, Any] = field(default_factory=dict)
    """Merged into every service config, section by section (e.g. ``{"failsafe": {...}}``)."""
    sim_overrides: Mapping[str, Any] = field(default_factory=dict)
    """Extra :class:`SimulatorConfig` fields for every simulator."""
    start_timeout_s: float = 30.0
    """Time for one service process to show its liveliness token, s."""
    stop_timeout_s: float = 15.0
    """Time a service gets after SIGTERM before it is killed, s."""
    log_level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = "INFO"
    """The services' log level (their logs go to files in the run folder)."""
    autopilot: SitlOptions | None = None
    """Fly real ArduCopter SITL instances instead of the built-in simulator."""
    log_time: bool = False
    """Timestamp the services' log lines (``run --log-time``; benchmarks read phase times)."""
    web_port: int | None = None
    """Serve the live web map on 127.0.0.1:<port> during the flight (0: a free port; ``None``:
    no map). Needs the ``gcs`` extra (aiohttp)."""
    web_linger_s: float = 0.0
    """Keep the map served this long after the flight, s."""

    @property
    def ready_timeout_s(self) -> float:
        """How long the fleet may take to report ``ready`` after start-up, s."""
        if self.autopilot is not None:
            return self.autopilot.ready_timeout_s
        return self.ready_after_s + 60.0


@dataclass(slots=True)
class DroneHandle:
    """One drone of the fleet: its vehicle (simulator or SITL), its service process, files."""

    spec: DroneSpec
    index: int
    simulator: CopterSimulator | None
    """The in-process simulator (``None`` when the drone is a SITL instance)."""
    config_path: Path
    log_path: Path
    listen_port: int
    connect_ports: list[int]
    process: subprocess.Popen[bytes] | None = None
    starts: int = 0
    sitl: SitlVehicle | None = None
    """The ArduCopter SITL instance (``None`` with the built-in simulator)."""

    @property
    def uav_id(self) -> str:
        """The drone's id."""
        return self.spec.uav_id

    @property
    def mavsdk_url(self) -> str:
        """Where the drone's service connects to its vehicle."""
        if self.sitl is not None:
            return self.sitl.mavsdk_url
        assert self.simulator is not None
        return self.simulator.mavsdk_url

    @property
    def system_id(self) -> int:
        """The vehicle's MAVLink system id."""
        if self.sitl is not None:
            return self.sitl.system_id
        assert self.simulator is not None
        return self.simulator.config.system_id

    def start_vehicle(self) -> None:
        """Start the simulator or the SITL process."""
        if self.sitl is not None:
            self.sitl.start()
        elif self.simulator is not None:
            self.simulator.start()

    def stop_vehicle(self) -> None:
        """Stop the simulator or the SITL process (idempotent)."""
        if self.sitl is not None:
            self.sitl.stop()
        elif self.simulator is not None:
            self.simulator.stop()

    def service_running(self) -> bool:
        """Whether the service process is alive."""
        return self.process is not None and self.process.poll() is None


def _merge(base: dict[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in overrides.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _tail(path: Path, lines: int = 15) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return "(no log)"
    return "\n".join(text.splitlines()[-lines:])


class DemoFleet:
    """Simulators + one ``mapof-service run`` process per drone + a signing GCS, on loopback.

    ``run_dir`` receives the generated configs, keys and the services' own logs;
    ``flight_log_dir`` the services' JSONL flight recorder files.
    """

    def __init__(
        self,
        scenario: FleetScenario,
        run_dir: Path,
        flight_log_dir: Path,
        options: FleetOptions | None = None,
    ) -> None:
        self.scenario = scenario
        # Absolute: the services run with the run folder as their working directory.
        self.run_dir = run_dir.resolve()
        self.flight_log_dir = flight_log_dir.resolve()
        self.options = options or FleetOptions()
        origin = scenario.origin
        self.frame = LocalFrame(origin.lat_deg, origin.lon_deg, origin.alt_amsl_m)
        self.drones: dict[str, DroneHandle] = {}
        self.gcs_port = 0
        self.public_key_path = self.run_dir / "keys" / "gcs.pub.pem"
        self.private_key_path = self.run_dir / "keys" / "gcs.key.pem"
        self._gcs: GcsClient | None = None
        self._signer: CommandSigner | None = None

    # ------------------------------------------------------------------ lifecycle

    @property
    def gcs(self) -> GcsClient:
        """The open GCS client."""
        if self._gcs is None:
            raise RuntimeError("DemoFleet is not open")
        return self._gcs

    async def __aenter__(self) -> Self:
        try:
            await self._open()
        except BaseException:
            await self.aclose()
            raise
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.aclose()

    async def _open(self) -> None:
        for folder in (self.run_dir / "keys", self.run_dir / "configs", self.flight_log_dir):
            folder.mkdir(parents=True, exist_ok=True)
        private_key = write_keypair(self.private_key_path, self.public_key_path)
        self._signer = CommandSigner(
            private_key, counter_path=self.run_dir / "keys" / "gcs-counter.json"
        )
        self.gcs_port = free_tcp_port()
        gcs = GcsClient(
            loopback_zenoh_config(self.gcs_port),
            fleet=self.scenario.fleet,
            gcs_id="gcs",
            signer=self._signer,
            stale_after_s=1.0,
        )
        await gcs.__aenter__()
        self._gcs = gcs
        for index, spec in enumerate(self.scenario.drones):
            handle = self._prepare_drone(index, spec)
            self.drones[spec.uav_id] = handle
            handle.start_vehicle()
        for handle in self.drones.values():
            await self.start_service(handle.uav_id)

    def _vehicle_for(
        self, index: int, spec: DroneSpec
    ) -> tuple[CopterSimulator | None, SitlVehicle | None]:
        origin = self.scenario.origin
        autopilot = self.options.autopilot
        if autopilot is not None:
            # SITL's home is where it boots: the drone's start, on the scenario's ground.
            lat_deg, lon_deg = self.frame.to_geodetic(spec.start[0], spec.start[1])
            return None, SitlVehicle(
                autopilot,
                uav_id=spec.uav_id,
                instance=autopilot.instance_base + index,
                system_id=index + 1,
                home=(lat_deg, lon_deg, origin.alt_amsl_m, 0.0),
                log_path=self.run_dir / f"{spec.uav_id}.sitl.log",
            )
        sim_config = SimulatorConfig.model_validate(
            {
                "system_id": index + 1,
                "udp_port": free_udp_port(),
                "home_lat_deg": origin.lat_deg,
                "home_lon_deg": origin.lon_deg,
                "home_alt_amsl_m": origin.alt_amsl_m,
                "start_east_m": spec.start[0],
                "start_north_m": spec.start[1],
                "ready_after_s": self.options.ready_after_s,
                "position_after_s": self.options.ready_after_s / 4.0,
                "armable_after_s": self.options.ready_after_s / 2.0,
                "seed": index,
                **self.options.sim_overrides,
            }
        )
        return CopterSimulator(sim_config), None

    def _prepare_drone(self, index: int, spec: DroneSpec) -> DroneHandle:
        simulator, sitl = self._vehicle_for(index, spec)
        listen_port = free_tcp_port()
        # Each drone connects to the GCS and to the drones started before it (one direction
        # per pair, as docs/security.md advises); gossip is off, so these are all its links.
        connect_ports = [self.gcs_port] + [d.listen_port for d in self.drones.values()]
        handle = DroneHandle(
            spec=spec,
            index=index,
            simulator=simulator,
            sitl=sitl,
            config_path=self.run_dir / "configs" / f"{spec.uav_id}.yaml",
            log_path=self.run_dir / f"{spec.uav_id}.service.log",
            listen_port=listen_port,
            connect_ports=connect_ports,
        )
        data = self.service_config_data(handle)
        try:
            ServiceConfig(**data)  # refuse a bad config here, before anything flies
        except ValidationError as exc:
            problems = "; ".join(
                f"{'.'.join(str(p) for p in e['loc']) or '(config)'}: {e['msg']}"
                for e in exc.errors(include_url=False)
            )
            raise FleetConfigError(
                f"the scenario gives {spec.uav_id} a service config the service refuses: "
                f"{problems}"
            ) from exc
        handle.config_path.write_text(
            "# Generated by mapof-service demo; the service's own config format.\n"
            + yaml.safe_dump(data, sort_keys=False),
            encoding="utf-8",
        )
        return handle

    def service_config_data(self, handle: DroneHandle) -> dict[str, Any]:
        """The service config (as plain data) the demo writes for ``handle``."""
        scenario = self.scenario
        spec = handle.spec
        data: dict[str, Any] = {
            "uav_id": spec.uav_id,
            "fleet": scenario.fleet,
            "fcu": {
                "kind": "mavsdk",
                "url": handle.mavsdk_url,
                "system_id": handle.system_id,
                "connect_timeout_s": 20.0,
                "ready_timeout_s": max(60.0, self.options.ready_timeout_s - 10.0),
                # Loopback telemetry arrives at 20 Hz: a tight age keeps the latency budget,
                # and so the speed bound, compatible with the scenario's max speed.
                "telemetry_max_age_s": 0.25,
            },
            "origin": scenario.origin.model_dump(),
            "goal": {"x_m": spec.goal[0], "y_m": spec.goal[1]},
            "obstacles": [o.model_dump() for o in scenario.obstacles],
            "mapof": scenario.mapof.model_dump(),
            "control_law": scenario.control_law,
            **(
                {"mapof_plus": scenario.mapof_plus.model_dump()}
                if scenario.mapof_plus is not None
                else {}
            ),
            "flight": {
                "altitude_m": scenario.altitude_of(spec),
                "arrived_action": "hold",
                "takeoff_timeout_s": 30.0,
            },
            "control": {
                "output_mode": self.options.output_mode,
                "max_speed_m_s": scenario.max_speed_m_s,
            },
            "failsafe": {
                "guided_timeout_s": 1.0,
                "shutdown_action": self.options.shutdown_action,
                "rtl_altitude_slot": handle.index,
            },
            "zenoh": loopback_zenoh_config(handle.listen_port, handle.connect_ports).model_dump(
                mode="json", exclude_none=True
            ),
            "signing": {
                "gcs_public_key_path": str(self.public_key_path),
                "counter_store_path": str(self.run_dir / "keys" / f"{spec.uav_id}-counter.json"),
            },
            "recorder": {"enabled": True, "folder": str(self.flight_log_dir)},
            "peer_stale_after_s": 0.2,
            "health_file_path": str(self.run_dir / f"{spec.uav_id}.health"),
            "log_level": self.options.log_level,
        }
        return _merge(data, self.options.service_overrides)

    async def start_service(self, uav_id: str) -> None:
        """Start (or restart) ``uav_id``'s service process and wait for its liveliness token."""
        handle = self.drones[uav_id]
        if handle.service_running():
            raise FleetError(f"{uav_id}: service already running")
        env = {key: value for key, value in os.environ.items() if not key.startswith("MAPOF_")}
        env["PYTHONPATH"] = os.pathsep.join(
            [str(_SOURCE_ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]
        )
        env["PYTHONUNBUFFERED"] = "1"
        handle.starts += 1
        with handle.log_path.open("ab") as log:
            log.write(f"--- start {handle.starts} at {time.strftime('%H:%M:%S')} ---\n".encode())
            log.flush()
            # Started from the loop's own thread on purpose: the guard's parent-death signal
            # belongs to the thread that forks, and this one lives as long as the demo.
            handle.process = subprocess.Popen(  # noqa: ASYNC220 - a fork/exec, milliseconds
                [
                    sys.executable,
                    "-m",
                    "mapof_service.demo.guard",
                    str(os.getpid()),
                    sys.executable,
                    "-m",
                    "mapof_service",
                    "run",
                    "--config",
                    str(handle.config_path),
                    *(["--log-time"] if self.options.log_time else []),
                ],
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                env=env,
                cwd=str(self.run_dir),
            )
        _log.info("started %s service pid %d", uav_id, handle.process.pid)
        gcs = self.gcs
        deadline = time.monotonic() + self.options.start_timeout_s
        while uav_id not in gcs.alive_uavs:
            if not handle.service_running():
                raise FleetError(
                    f"{uav_id}: service exited with code {handle.process.returncode} at start-up; "
                    f"last lines of {handle.log_path}:\n{_tail(handle.log_path)}"
                )
            if time.monotonic() > deadline:
                raise FleetError(
                    f"{uav_id}: no liveliness token within {self.options.start_timeout_s:g} s; "
                    f"last lines of {handle.log_path}:\n{_tail(handle.log_path)}"
                )
            await asyncio.sleep(POLL_PERIOD_S)

    def kill_service(self, uav_id: str) -> None:
        """SIGKILL ``uav_id``'s service (as a crash would); returns at once."""
        handle = self.drones[uav_id]
        if handle.process is not None and handle.process.poll() is None:
            handle.process.kill()

    async def wait_service_exit(self, uav_id: str, timeout_s: float) -> int:
        """Wait for ``uav_id``'s service process to end; its exit code."""
        handle = self.drones[uav_id]
        process = handle.process
        if process is None:
            return 0
        deadline = time.monotonic() + timeout_s
        while process.poll() is None:
            if time.monotonic() > deadline:
                raise FleetError(f"{uav_id}: service still running after {timeout_s:g} s")
            await asyncio.sleep(POLL_PERIOD_S)
        return process.returncode

    async def stop_service(self, uav_id: str) -> int | None:
        """SIGTERM ``uav_id``'s service, SIGKILL after ``stop_timeout_s``; its exit code."""
        process = self.drones[uav_id].process
        if process is None:
            return None
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
        try:
            return await self.wait_service_exit(uav_id, self.options.stop_timeout_s)
        except FleetError:
            _log.warning("%s did not stop on SIGTERM: killing it", uav_id)
            process.kill()
            return await self.wait_service_exit(uav_id, 5.0)

    async def aclose(self) -> None:
        """Stop every service, then every simulator, then the GCS (each step bounded)."""
        try:
            running = [h.uav_id for h in self.drones.values() if h.process is not None]
            results = await asyncio.gather(
                *(self.stop_service(uav_id) for uav_id in running), return_exceptions=True
            )
            for uav_id, result in zip(running, results, strict=True):
                if isinstance(result, BaseException):
                    _log.error("stopping %s failed: %s", uav_id, result)
        finally:
            self._force_cleanup()
            gcs, self._gcs = self._gcs, None
            if gcs is not None:
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(gcs.__aexit__(None, None, None), 10.0)

    def _force_cleanup(self) -> None:
        # Synchronous last resort: nothing of ours outlives the fleet, even when cancelled.
        for handle in self.drones.values():
            process = handle.process
            if process is not None and process.poll() is None:
                process.kill()
                with contextlib.suppress(subprocess.TimeoutExpired):
                    process.wait(5.0)
        for handle in self.drones.values():
            handle.stop_vehicle()

    # ------------------------------------------------------------------ observing

    def states(self) -> dict[str, UavState]:
        """The latest state of every drone the GCS has heard, by id."""
        return {entry.uav_id: entry.state for entry in self.gcs.entries()}

    def local_position(self, state: UavState) -> tuple[float, float]:
        """A drone state's position in the scenario's local frame (east, north), m."""
        point = self.frame.to_local(state.lat_deg, state.lon_deg)
        return (point.x, point.y)

    def check_services(self, allow_stopped: Sequence[str] = ()) -> None:
        """Raise :class:`FleetError` if a service process ended that should be running."""
        for handle in self.drones.values():
            if handle.sitl is not None and handle.sitl.exit_code() is not None:
                raise FleetError(
                    f"{handle.uav_id}: SITL exited with code {handle.sitl.exit_code()}; last "
                    f"lines of {handle.sitl.log_path}:\n{_tail(handle.sitl.log_path)}"
                )
            if handle.uav_id in allow_stopped or handle.process is None:
                continue
            code = handle.process.poll()
            if code is not None:
                raise FleetError(
                    f"{handle.uav_id}: service exited with code {code}; last lines of "
                    f"{handle.log_path}:\n{_tail(handle.log_path)}"
                )

    async def wait_until(
        self,
        predicate: Callable[[dict[str, UavState]], bool],
        timeout_s: float,
        what: str,
        *,
        on_poll: Callable[[dict[str, UavState]], None] | None = None,
        allow_stopped: Sequence[str] = (),
    ) -> dict[str, UavState]:
        """Poll the fleet's states until ``predicate`` holds; :class:`FleetError` on timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            states = self.states()
            if on_poll is not None:
                on_poll(states)
            if predicate(states):
                return states
            self.check_services(allow_stopped)
            if time.monotonic() > deadline:
                shown = ", ".join(f"{k}={v.state.value}" for k, v in sorted(states.items()))
                raise FleetError(f"not within {timeout_s:g} s: {what} (states: {shown or '-'})")
            await asyncio.sleep(POLL_PERIOD_S)

    async def wait_states(
        self,
        wanted: MissionState | set[MissionState],
        timeout_s: float,
        *,
        uav_ids: Sequence[str] | None = None,
        on_poll: Callable[[dict[str, UavState]], None] | None = None,
    ) -> dict[str, UavState]:
        """Wait until every drone in ``uav_ids`` (default all) is in one of ``wanted``."""
        targets = list(uav_ids) if uav_ids is not None else list(self.drones)
        allowed = {wanted} if isinstance(wanted, MissionState) else set(wanted)
        names = "/".join(sorted(s.value for s in allowed))
        return await self.wait_until(
            lambda states: all(
                uav_id in states and states[uav_id].state in allowed for uav_id in targets
            ),
            timeout_s,
            f"{', '.join(targets)} in {names}",
            on_poll=on_poll,
        )

    # ------------------------------------------------------------------ commanding

    async def command(
        self,
        verb: CommandVerb,
        targets: Literal["all"] | Sequence[str] = "all",
        *,
        require_accepted: bool = True,
        timeout_s: float = 5.0,
    ) -> list[CommandResult]:
        """Send a signed command; with ``require_accepted`` raise unless every target accepted."""
        results = await self.gcs.send(verb, targets, timeout_s=timeout_s)
        if require_accepted:
            expected = set(self.drones) if targets == "all" else set(targets)
            accepted = {r.uav_id for r in results if r.accepted}
            if not expected <= accepted:
                shown = "; ".join(f"{r.uav_id}: {r.outcome.value} ({r.reason})" for r in results)
                raise FleetError(
                    f"{verb.value} not accepted by every drone: {shown or 'no answer'}"
                )
        return results
