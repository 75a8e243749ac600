"""DemoFleet start-up and clean-up (real processes, real Zenoh; no flight)."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
import yaml

from mapof_service.demo.fleet import DemoFleet, FleetOptions
from mapof_service.demo.runner import run_demo
from mapof_service.demo.scenario import DEFAULT_SCENARIO_PATH, load_fleet_scenario

CROSSING_2 = DEFAULT_SCENARIO_PATH.with_name("crossing-2.yaml")

pytestmark = [
    pytest.mark.timeout(60),
    pytest.mark.filterwarnings("ignore::mapof_service.core.law.PaperConditionWarning"),
]


async def test_fleet_generates_loopback_signed_configs_and_cleans_up(tmp_path: Path) -> None:
    """Each drone: own process + simulator, loopback Zenoh without scouting, GCS public key only."""
    scenario = load_fleet_scenario(CROSSING_2)  # two processes are enough (CI time)
    fleet = DemoFleet(scenario, tmp_path / "run", tmp_path / "logs", FleetOptions())
    async with fleet:
        assert fleet.gcs.alive_uavs == {"uav1", "uav2"}
        for handle in fleet.drones.values():
            assert handle.service_running() and handle.simulator.running
            assert handle.simulator.config.speed_limit_m_s == 10.0  # ArduCopter's default
            config = yaml.safe_load(handle.config_path.read_text(encoding="utf-8"))
            zenoh = config["zenoh"]
            assert zenoh["multicast_scouting"] is False and zenoh["gossip_scouting"] is False
            endpoints = zenoh["listen_endpoints"] + zenoh["connect_endpoints"]
            assert all(e.startswith("tcp/127.0.0.1:") for e in endpoints), endpoints
            assert f"tcp/127.0.0.1:{fleet.gcs_port}" in zenoh["connect_endpoints"]
            assert config["signing"]["gcs_public_key_path"] == str(fleet.public_key_path)
            assert "private" not in handle.config_path.read_text(encoding="utf-8").lower()
            assert config["fcu"]["url"] == handle.simulator.mavsdk_url
        processes = [h.process for h in fleet.drones.values()]
    assert all(p is not None and p.poll() is not None for p in processes)
    assert not any(h.simulator.running for h in fleet.drones.values())


async def test_refused_speed_is_a_config_error_before_anything_flies(tmp_path: Path) -> None:
    """A scenario speed the service's bound refuses: bad_config, the message names the bound."""
    # On the paper's law, whose acting distance is r_d (mapof_plus acts far earlier).
    scenario = load_fleet_scenario(DEFAULT_SCENARIO_PATH).model_copy(
        update={"max_speed_m_s": 4.0, "control_law": "mapof"}
    )
    outcome = await run_demo(scenario, tmp_path / "out", stream=io.StringIO(), tty=False)
    assert outcome.bad_config and outcome.exit_code == 1
    assert outcome.error is not None
    assert "max_speed_m_s = 4.0 m/s is above the speed bound" in outcome.error
    assert not list((tmp_path / "out" / "logs").glob("*.jsonl"))
