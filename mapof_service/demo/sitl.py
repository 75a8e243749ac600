"""Real ArduCopter SITL instances for ``mapof-service demo --autopilot PATH``.

One :class:`SitlVehicle` per drone: the ``arducopter`` binary started in its own temporary
folder (it writes ``eeprom.bin`` and logs there; wiped with ``-w``), at the drone's start as its
home, with its MAVLink system id, through :mod:`mapof_service.demo.guard` (SIGTERM if the demo
dies; SITL also exits by itself when its parent process is gone, ``SITL_State.cpp``).

Nothing listens beyond loopback that an option can prevent. Every serial port is given
explicitly: ``SERIAL0`` sends MAVLink to the drone's service (``udpclient:127.0.0.1:PORT``, the
service listens with ``udpin://127.0.0.1:PORT``), the simulated GPS stays on ``SERIAL3``
(``GPS1``), every other port is ``none`` -- SITL's defaults (``tcp:0:wait``, ``tcp:2`` …) are TCP
listeners on 0.0.0.0 (``UARTDriver::_tcp_start_connection`` binds ``INADDR_ANY``, the address is
not configurable). ``--console`` is passed as well: it turns any TCP serial port SITL might still
open into the process's stdin/stdout instead of a listener (``UARTDriver::_console``). What no
option moves: the RC-input UDP socket (``AP_RCProtocol_UDP`` binds ``0.0.0.0:5501 + 10·N``, N =
the instance number; it only reads RC frames): ``SitlOptions.preload`` names an ``LD_PRELOAD``
shim that rebinds it to 127.0.0.1 (docs/demo.md).

Scheduling: SITL simulates the flight controller's own processor and must keep real time; when
it is not scheduled, its clock and its MAVLink stop together and the services fail safe on a
"lost" FCU link. ``nice`` cannot protect it on a shared machine with the kernel's autogroup
scheduling (``/proc/sys/kernel/sched_autogroup_enabled``): every session is a scheduling group
of equal weight, so a benchmark started under ``nice`` in another terminal still takes a whole
group's share. Measured on the 2-core development machine (load 12-15): SITL at niceness 0
stopped sending for up to 1.8 s while its own clock advanced 0.05-0.5 s, its run-queue wait
seconds (docs/demo.md, "Acceptance on SITL"). So the launcher gives every instance the
round-robin real-time policy at the lowest priority (``SCHED_RR`` 1, ``SitlOptions.realtime``)
when it may (root, or an ``RLIMIT_RTPRIO``); SITL needs ~4 % of a core, and the kernel's
real-time throttling (``sched_rt_runtime_us``) still bounds a runaway. Not permitted: SITL runs
at the demo's niceness, with a warning. The services stay at normal priority (they are what is
measured).

Readiness is the service's own: it reports ``ready`` only once the autopilot has a position,
home and arms (ArduCopter's EKF needs ~40 s after a wiped boot).
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from mapof_service.vehicle.sim.testing import free_udp_port

_log = logging.getLogger(__name__)

#: SITL's serial ports (``SITL_State.h``: ``_serial_path[9]``; ``--serial9`` is out of range).
SERIAL_PORTS = range(9)
#: Ports SITL connects to simulated devices, kept as they are: ``SERIAL3`` = the first GPS.
SIMULATED_DEVICES = {3: "GPS1", 4: "GPS2"}
#: Where ArduPilot keeps the copter defaults, relative to the tree ``build/sitl/bin`` is in.
DEFAULTS_IN_TREE = Path("Tools/autotest/default_params/copter.parm")


def scheduling_note() -> str | None:
    """Why SITL might miss real time here (``None`` = nothing known against it).

    SITL inherits the demo's niceness: under ``nice`` it yields to everything else in its
    session and misses its real-time deadlines.
    """
    niceness = os.nice(0)
    if niceness > 0:
        return (
            f"the demo runs at niceness {niceness} and every SITL instance inherits it: SITL "
            "keeps real time only when it gets the CPU at once (run the demo without nice)"
        )
    return None


class SitlError(RuntimeError):
    """A SITL instance could not be started or ended early (the message says why)."""


@dataclass(frozen=True, slots=True)
class SitlOptions:
    """How to run the ArduCopter SITL binary."""

    binary: Path
    """The ``arducopter`` executable (``build/sitl/bin/arducopter``)."""
    defaults: Path | None = None
    """A defaults parameter file (``--defaults``); ``None`` = look for copter.parm in the tree."""
    instance_base: int = 0
    """Instance number of the first drone (``-I``; SITL adds 10 × N to its own ports)."""
    model: str = "quad"
    """The SITL vehicle model (``--model``)."""
    speedup: float = 1.0
    """SITL's simulation speed-up (``--speedup``); the service runs in real time: keep 1."""
    ready_timeout_s: float = 180.0
    """How long the demo waits for every drone to report ``ready``, s (EKF start-up ~40 s)."""
    preload: Path | None = None
    """A shared library for ``LD_PRELOAD`` (e.g. a loopback-only bind shim for the RC socket)."""
    realtime: bool = True
    """Run SITL under ``SCHED_RR`` priority 1 when permitted (module docstring)."""

    def resolved_defaults(self) -> Path | None:
        """The defaults file to pass: the given one, else copter.parm of the binary's tree."""
        if self.defaults is not None:
            return self.defaults
        binary = self.binary.resolve()
        # build/sitl/bin/arducopter -> the tree is three levels up.
        candidate = binary.parents[3] / DEFAULTS_IN_TREE if len(binary.parents) > 3 else None
        return candidate if candidate is not None and candidate.is_file() else None


def check_binary(path: Path) -> str | None:
    """Why ``path`` cannot be the SITL binary (``None`` if it can)."""
    if not path.exists():
        return f"--autopilot {str(path)!r}: no such file"
    if not path.is_file() or not os.access(path, os.X_OK):
        return f"--autopilot {str(path)!r}: not an executable file"
    return None


def serial_arguments(mavlink_port: int) -> list[str]:
    """``--serialN`` for every SITL serial port: MAVLink to loopback, GPS, the rest ``none``."""
    out: list[str] = []
    for number in SERIAL_PORTS:
        if number == 0:
            device = f"udpclient:127.0.0.1:{mavlink_port}"
        else:
            device = SIMULATED_DEVICES.get(number, "none")
        out += [f"--serial{number}", device]
    return out


class SitlVehicle:
    """One ArduCopter SITL process for one drone (start, check, stop)."""

    def __init__(
        self,
        options: SitlOptions,
        *,
        uav_id: str,
        instance: int,
        system_id: int,
        home: tuple[float, float, float, float],
        log_path: Path,
    ) -> None:
        self.options = options
        self.uav_id = uav_id
        self.instance = instance
        self.system_id = system_id
        self.home = home
        self.log_path = log_path
        self.mavlink_port = free_udp_port()
        self.process: subprocess.Popen[bytes] | None = None
        self.realtime = False
        """Whether the running instance has the real-time policy (``SitlOptions.realtime``)."""
        self._workdir: tempfile.TemporaryDirectory[str] | None = None

    @property
    def mavsdk_url(self) -> str:
        """Where the service listens for this instance's MAVLink."""
        return f"udpin://127.0.0.1:{self.mavlink_port}"

    @property
    def workdir(self) -> Path | None:
        """The instance's temporary folder while it runs."""
        return Path(self._workdir.name) if self._workdir is not None else None

    def command(self) -> list[str]:
        """The SITL command line (without the guard)."""
        lat, lon, alt, heading = self.home
        argv = [
            str(self.options.binary.resolve()),
            "-w",
            "--console",
            "-I",
            str(self.instance),
            "--model",
            self.options.model,
            "--speedup",
            f"{self.options.speedup:g}",
            "--home",
            f"{lat:.8f},{lon:.8f},{alt:.2f},{heading:g}",
            "--sysid",
            str(self.system_id),
            *serial_arguments(self.mavlink_port),
        ]
        defaults = self.options.resolved_defaults()
        if defaults is not None:
            argv += ["--defaults", str(defaults.resolve())]
        return argv

    def start(self) -> None:
        """Start the instance in a fresh temporary folder (its output goes to ``log_path``)."""
        if self.process is not None:
            raise SitlError(f"{self.uav_id}: SITL already started")
        self._workdir = tempfile.TemporaryDirectory(prefix=f"mapof-sitl-{self.uav_id}-")
        argv = self.command()
        env = dict(os.environ)
        if self.options.preload is not None:
            env["LD_PRELOAD"] = str(self.options.preload.resolve())
        with self.log_path.open("ab") as log:
            log.write(("--- " + " ".join(argv) + "\n").encode())
            log.flush()
            # The guard: SIGTERM if the demo dies (SITL also polls its parent pid itself).
            self.process = subprocess.Popen(
                [sys.executable, "-m", "mapof_service.demo.guard", str(os.getpid()), *argv],
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                cwd=self._workdir.name,
                env=env,
            )
        self.realtime = self._make_realtime(self.process.pid)
        with self.log_path.open("ab") as log:
            policy = "SCHED_RR 1" if self.realtime else f"normal, niceness {os.nice(0)}"
            log.write(f"--- scheduling: {policy}\n".encode())
        _log.info(
            "started SITL %s pid %d instance %d sysid %d -> %s (%s)",
            self.uav_id,
            self.process.pid,
            self.instance,
            self.system_id,
            self.mavsdk_url,
            "SCHED_RR 1" if self.realtime else "normal priority",
        )

    def _make_realtime(self, pid: int) -> bool:
        """Give the just-started process ``SCHED_RR`` 1 (kept across its exec into SITL).

        Set before SITL starts its threads (the guard is still a starting Python), which inherit
        it; threads that exist already are set too. False (and a warning) when not permitted.
        """
        if not self.options.realtime or not hasattr(os, "sched_setscheduler"):
            return False
        param = os.sched_param(1)
        try:
            os.sched_setscheduler(pid, os.SCHED_RR, param)
            with contextlib.suppress(OSError):
                for task in Path(f"/proc/{pid}/task").iterdir():
                    os.sched_setscheduler(int(task.name), os.SCHED_RR, param)
        except PermissionError:
            _log.warning(
                "%s: SITL at normal priority (SCHED_RR not permitted: needs root or an "
                "RLIMIT_RTPRIO); under machine load it can fall behind real time",
                self.uav_id,
            )
            return False
        except ProcessLookupError:
            return False  # it ended at once: exit_code() says so
        return True

    def exit_code(self) -> int | None:
        """The process's exit code once it has ended, else ``None``."""
        return None if self.process is None else self.process.poll()

    def stop(self, timeout_s: float = 5.0) -> None:
        """SIGTERM, SIGKILL after ``timeout_s``; remove the temporary folder. Idempotent."""
        process = self.process
        if process is not None and process.poll() is None:
            process.send_signal(signal.SIGTERM)
            try:
                process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                process.kill()
                with contextlib.suppress(subprocess.TimeoutExpired):
                    process.wait(timeout_s)
        workdir, self._workdir = self._workdir, None
        if workdir is not None:
            with contextlib.suppress(OSError):
                workdir.cleanup()
            if workdir.name and Path(workdir.name).exists():
                shutil.rmtree(workdir.name, ignore_errors=True)
