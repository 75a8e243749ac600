# mapof-service config for drone uav1 on its Raspberry Pi (install as /etc/mapof-service/uav.yaml).
# Validate with `mapof-service check-config configs/uav1.yaml`; the JSON Schema is
# `mapof-service schema`. Every field can be overridden from the environment as
# MAPOF_<SECTION>__<FIELD>, e.g. MAPOF_FCU__URL=udpin://127.0.0.1:14550 for the MAVLink simulator.
uav_id: uav1
fleet: field1

fcu:
  kind: mavsdk                          # the real ArduPilot through mavsdk >= 4.1
  url: serial:///dev/ttyAMA0:921600     # Pi UART to the flight controller (TELEM2)
  system_id: 1                          # the vehicle's MAVLink id (unique per drone)
  component_id: 191                     # onboard computer
  connect_timeout_s: 30
  ready_timeout_s: 120                  # ArduCopter's EKF needs ~40 s for a position estimate
  telemetry_max_age_s: 0.3              # older position = FCU link lost

origin:                                 # the local frame's origin (x east, y north)
  lat_deg: 47.397742
  lon_deg: 8.545594
  alt_amsl_m: 488.0

goal: {x_m: 20.0, y_m: -1.0}            # a start command may carry another goal

obstacles:                              # static obstacles: local metres or lat_deg/lon_deg
  - {x_m: -8.0, y_m: -0.5, radius_m: 0.5}
  - {x_m: 8.0, y_m: -1.5, radius_m: 0.5}

mapof:                                  # the paper's Test 2 values (r_m 3, r_d 6, targets 8 m)
  k_eta: 1.0
  k_g: 2.0
  k_zeta: 2.0
  r_m: 3.0
  r_d: 6.0
  temp_target_distance_m: 8.0
  side_hysteresis_m: 0.1

flight:
  altitude_m: 5.0
  arrival_tolerance_m: 0.5
  arrived_action: hold

control:
  rate_hz: 20
  output_mode: velocity                 # velocity | position | goto (docs/service.md)
  max_speed_m_s: 0.7                    # must fit the speed bound (0.75 here): check-config prints it
  max_accel_m_s2: 2.5                   # a: ArduCopter's default WPNAV_ACCEL (the FCU's value is checked)
  max_jerk_m_s3: 5.0                    # ArduCopter's default PSC_JERK_XY (with a, gives the lag τ)
  set_autopilot_limits: false           # true = write the two above to the FCU (restored at exit)
  k_d: 3.0
  min_approach_speed_m_s: 0.3
  handover_distance_m: 1.0
  position_lookahead_s: 1.0
  vehicle_radius_m: 0.5
  stats_interval_s: 10

failsafe:
  stall_timeout_s: 0.5
  guided_timeout_s: 1.0                 # GUID_TIMEOUT: a velocity target dies after this
  gcs_lost_action: continue             # continue | hold | land | rtl
  gcs_lost_grace_s: 5
  stuck_time_s: 15
  stuck_min_progress_m: 0.5
  stuck_crowd_time_s: 180               # mapof_plus: giving way / on the route is no stuck time, up to this
  geofence_max_distance_m: 100
  geofence_max_altitude_m: 30
  geofence_action: rtl
  low_battery_percent: 25
  shutdown_action: hold
  rtl_altitude_m: 15
  rtl_altitude_step_m: 3
  rtl_altitude_slot: 0                  # uav1 returns at 15 m, uav2 at 18 m

peer_stale_after_s: 0.5
peer_forget_after_s: 10

zenoh:                                  # mutual TLS + usrpwd + ACL (docs/security.md)
  # Material: mapof-gcs make-certs /etc/mapof-service/fleet --fleet field1 --gcs gcs \
  #   --drones uav1,uav2 --san 10.42.0.1 --san 10.42.0.11 --san 10.42.0.12
  # then copy ca.pem, uav1.pem, uav1.key, uav1.password, users.txt, acl.json5 and
  # gcs-command.pub.pem to this drone (never ca.key or gcs-command.key).
  mode: peer
  listen_endpoints: ["tls/0.0.0.0:7447"]
  connect_endpoints: ["tls/10.42.0.1:7447", "tls/10.42.0.12:7447"]   # the GCS and uav2 (uav2 does not connect back: zenoh #2577)
  multicast_scouting: false
  lease_ms: 2000
  tls:
    root_ca_certificate_path: /etc/mapof-service/fleet/ca.pem
    certificate_path: /etc/mapof-service/fleet/uav1.pem
    private_key_path: /etc/mapof-service/fleet/uav1.key
  usrpwd:
    user: uav1
    password_file_path: /etc/mapof-service/fleet/uav1.password
    dictionary_file_path: /etc/mapof-service/fleet/users.txt   # we listen: who may connect
  acl_file_path: /etc/mapof-service/fleet/acl.json5

signing:
  gcs_public_key_path: /etc/mapof-service/fleet/gcs-command.pub.pem
  counter_store_path: /var/lib/mapof-service/counters.json

recorder:
  enabled: true
  folder: /var/lib/mapof-service/logs

log_level: INFO
