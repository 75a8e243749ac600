"""Optional extras: which commands need which, and the error a missing one gets.

The service on a Pi needs neither the MAVLink vehicle simulator's ``pymavlink`` (about 100 MB
with ``lxml``) nor ``matplotlib``; they come with the ``sim`` and ``plot`` extras
(``pip install -e '.[sim]'``). A command that needs a missing extra exits 2 with this message
instead of an ``ImportError`` traceback.
"""

from __future__ import annotations

import importlib.util
import sys

#: extra name -> (the module it provides, what it is for)
EXTRAS: dict[str, tuple[str, str]] = {
    "sim": ("pymavlink", "the MAVLink vehicle simulator"),
    "plot": ("matplotlib", "plots"),
    "gcs": ("aiohttp", "the web map"),
}


def missing_extra_message(extra: str, command: str) -> str | None:
    """``None`` if ``extra`` is installed, else a one-line error naming the install command."""
    module, purpose = EXTRAS[extra]
    if importlib.util.find_spec(module) is not None:
        return None
    return (
        f"mapof-service {command}: {purpose} needs {module!r}, which comes with the {extra!r} "
        f"extra: install it with  pip install -e '.[{extra}]'  (from a checkout) or "
        f"pip install 'mapof-service[{extra}]'"
    )


def require_extra(extra: str, command: str) -> bool:
    """Print the missing-extra error to stderr and return False, or return True."""
    message = missing_extra_message(extra, command)
    if message is None:
        return True
    print(message, file=sys.stderr)
    return False
