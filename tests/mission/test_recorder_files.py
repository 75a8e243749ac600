"""Which flight-recorder files a service writes: an adopted leg, a start refused at arming."""

from __future__ import annotations

from pathlib import Path

from mapof_service.commands.plot import plot_log
from mapof_service.demo.summary import flight_log_files, load_track, summarise
from mapof_service.mission.recorder import read_records
from mapof_service.vehicle.protocol import FlightMode
from peers.wire import CommandVerb as V
from peers.wire import MissionState as S
from tests.mission.conftest import Fleet, wait_for, wait_state


def _logs(fleet: Fleet, uav_id: str) -> list[Path]:
    return flight_log_files(fleet.tmp_path / "logs", uav_id)


async def test_a_service_adopting_a_copter_in_the_air_records_from_adoption_on(
    fleet: Fleet,
) -> None:
    """A restart over an airborne copter opens a recorder file: header, adoption, holding ticks."""
    drone = await fleet.launch(
        fleet.config("uav1"), prepare=lambda v: v.place_in_air(3.0, 1.0, 2.0, FlightMode.GUIDED)
    )
    await wait_state(drone, S.HOLDING, 5)
    recorder = drone.service.recorder
    assert recorder is not None
    await wait_for(lambda: recorder.written >= 10, 5, "ten records written")
    await fleet.stop_drone("uav1")  # closes (flushes) the file
    (path,) = _logs(fleet, "uav1")
    records = read_records(path)
    assert records[0]["type"] == "mission" and records[0]["goal"] == [10.0, 0.0]
    adoption = [r for r in records if r["type"] == "transition" and r["to"] == "holding"]
    assert adoption and "adopted" in adoption[0]["reason"]
    ticks = [r for r in records if r["type"] == "tick"]
    assert len(ticks) >= 5 and {t["state"] for t in ticks} == {"holding"}
    assert abs(ticks[0]["x_m"] - 3.0) < 0.3 and abs(ticks[0]["y_m"] - 1.0) < 0.3


async def test_a_start_refused_at_arming_leaves_a_log_plot_and_summary_understand(
    fleet: Fleet, tmp_path: Path
) -> None:
    """Arming denied: the mission log (no ticks) plots as 'not flown' and summarises with why."""
    drone = await fleet.launch(fleet.config("uav1"), prepare=lambda v: v.refuse("arm"))
    await wait_state(drone, S.READY)
    assert (await fleet.send(V.START, "uav1")).accepted
    await wait_for(lambda: "start failed" in drone.service.reason, 3, "start failure")
    await fleet.stop_drone("uav1")
    paths = _logs(fleet, "uav1")
    assert paths, "no mission log written"
    for path in paths:
        records = read_records(path)
        assert plot_log(records, tmp_path / f"{path.stem}.png", path.name) == sum(
            1 for r in records if r.get("type") == "tick" and r.get("x_m") is not None
        )
        assert (tmp_path / f"{path.stem}.png").stat().st_size > 5_000
    summary = summarise([load_track("uav1", paths)], [], r_m=2.0)
    (drone_summary,) = summary.drones
    assert not drone_summary.arrived and drone_summary.path_length_m == 0.0
    assert "start failed" in drone_summary.final_reason
    assert summary.failures and "did not arrive" in summary.failures[0]
