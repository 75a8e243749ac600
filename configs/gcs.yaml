# The ground station's settings: `mapof-gcs --config configs/gcs.yaml VERB` (docs/gcs.md).
# Every key is a field of peers.gcs.GcsSettings; `zenoh` is the same ZenohConfig the drones use.
# Command-line options (--fleet, --listen, --connect, --key, --expect, ...) override the file.
# Material from: mapof-gcs make-certs /etc/mapof/fleet --fleet alpha --gcs gcs --drones uav1,uav2
fleet: alpha
gcs_id: gcs

# The drones a one-shot command waits for (each until its liveliness token is seen, at most
# expect_timeout_s); a missing one is reported as not answering and the exit code is 1.
expect: [uav1, uav2]
expect_timeout_s: 5.0
# Without `expect` and without --targets: how long to listen for the drones before sending, s.
discovery_s: 1.5

signing_key_path: /etc/mapof/fleet/gcs-command.key
counter_path: /var/lib/mapof-gcs/gcs-command.counter   # must survive reboots (replay counter)

zenoh:
  mode: peer
  # The GCS listens; the drones connect to it and reconnect within reconnect_period_max_ms.
  listen_endpoints: ["tls/0.0.0.0:7447"]
  connect_endpoints: []
  multicast_scouting: false
  gossip_scouting: true
  lease_ms: 3000
  tls:
    root_ca_certificate_path: /etc/mapof/fleet/ca.pem
    certificate_path: /etc/mapof/fleet/gcs.pem
    private_key_path: /etc/mapof/fleet/gcs.key
    enable_mtls: true          # both sides must set it
    verify_name_on_connect: true
    tls_only: true             # refuse plain tcp/udp links
  usrpwd:
    user: gcs
    password: "<contents of /etc/mapof/fleet/gcs.password>"
    dictionary_file_path: /etc/mapof/fleet/users.txt   # the GCS listens: it checks the drones
  # overrides:
  #   access_control: { ... contents of acl.json5 ... }
