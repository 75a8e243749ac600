# mapof-service on a laptop with the in-process simulated vehicle (the paper's second-order
# model), no flight controller: `mapof-service run --config configs/sim.yaml`, then from another
# shell `mapof-gcs --fleet sim --connect tcp/127.0.0.1:7451 --insecure --targets uav1 start`.
# For the MAVLink simulator instead: MAPOF_FCU__KIND=mavsdk MAPOF_FCU__URL=udpin://127.0.0.1:14550
# MAPOF_CONTROL__MAX_SPEED_M_S=0.7 (ArduCopter follows ~1 s late: a lower speed bound, docs/service.md)
uav_id: uav1
fleet: sim

fcu:
  kind: simulated
  url: sim://in-process
  telemetry_max_age_s: 0.3

simulated:
  start_x_m: -20.0
  start_y_m: 0.0
  mass_kg: 0.619                        # the paper's QAV250
  k_d: 3.0
  climb_rate_m_s: 1.5

origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_amsl_m: 488.0}
goal: {x_m: 20.0, y_m: -1.0}
obstacles:
  - {x_m: -8.0, y_m: -0.5}
  - {x_m: 8.0, y_m: -1.5}

mapof: {k_eta: 1.0, k_g: 2.0, k_zeta: 2.0, r_m: 3.0, r_d: 6.0, temp_target_distance_m: 8.0}

flight: {altitude_m: 5.0}
control: {rate_hz: 20, output_mode: velocity, max_speed_m_s: 1.1}   # in-process model: τ = m/k_d
# One-shot `mapof-gcs start` leaves at once; with `hold` here, run `mapof-gcs ... status` alongside.
failsafe: {gcs_lost_action: continue, gcs_lost_grace_s: 5}

zenoh:
  mode: peer
  listen_endpoints: ["tcp/127.0.0.1:7451"]
  connect_endpoints: []
  multicast_scouting: false
  gossip_scouting: false

signing:
  insecure: true                        # bench use only: unsigned commands are accepted

recorder: {enabled: true, folder: logs}
health_file_path: logs/health.json
