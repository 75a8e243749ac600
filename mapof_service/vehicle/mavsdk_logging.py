"""Route the MAVSDK core's log (printed to stdout by default) into stdlib ``logging``.

``mavsdk.log_subscribe`` holds one process-wide callback; it is called on MAVSDK's own threads,
which is fine because ``logging`` is thread-safe.
"""

from __future__ import annotations

import logging
import threading

_CORE_LOGGER = logging.getLogger("mapof_service.vehicle.mavsdk_core")
_install_lock = threading.Lock()
_installed = False

#: mavsdk.LogLevel values (DEBUG 0, INFO 1, WARN 2, ERROR 3) to logging levels.
_LEVELS = {0: logging.DEBUG, 1: logging.INFO, 2: logging.WARNING, 3: logging.ERROR}


def _on_core_log(level: int, message: str, file: str | None, line: int) -> bool:
    _CORE_LOGGER.log(
        _LEVELS.get(int(level), logging.INFO),
        "%s",
        message,
        extra={"mavsdk_file": file or "", "mavsdk_line": line},
    )
    return True  # True suppresses MAVSDK's own stdout print


def install_mavsdk_log_bridge() -> None:
    """Route MAVSDK core log lines into the ``mapof_service.vehicle.mavsdk_core`` logger.

    Idempotent; call it before the first ``Mavsdk`` is constructed so nothing reaches stdout.
    """
    global _installed  # noqa: PLW0603 -- one process-wide MAVSDK log callback
    with _install_lock:
        if _installed:
            return
        import mavsdk

        mavsdk.log_subscribe(_on_core_log)
        _installed = True
