"""Optional extras: commands that need a missing one exit 2 and name it."""

from __future__ import annotations

import sys

import pytest

from mapof_service import cli
from mapof_service.extras import missing_extra_message


def test_installed_extras_give_no_message() -> None:
    """With pymavlink and matplotlib installed (the test extra), nothing is reported missing."""
    assert missing_extra_message("sim", "demo") is None
    assert missing_extra_message("plot", "plot") is None


@pytest.mark.parametrize(
    ("argv", "blocked", "extra"),
    [
        (["sim-vehicle"], "pymavlink", "sim"),
        (["demo", "--no-plot"], "pymavlink", "sim"),
        (["demo"], "matplotlib", "plot"),
        (["plot", "missing.jsonl", "-o", "x.png"], "matplotlib", "plot"),
        (["simulate", "configs/scenarios/paper_fig3.yaml", "--plot", "x.png"],
         "matplotlib", "plot"),
    ],
)
def test_command_without_its_extra_exits_2_naming_it(
    argv: list[str],
    blocked: str,
    extra: str,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """A missing optional module is an exit 2 with the pip command, not an ImportError."""
    monkeypatch.setitem(sys.modules, blocked, None)  # find_spec and import both see it missing
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert f"'{extra}' extra" in err and f".[{extra}]" in err and blocked in err
