"""The end-to-end demo: a simulated fleet flown through the real service, MAVSDK and Zenoh.

``mapof-service demo`` (see docs/demo.md) loads a fleet scenario (:mod:`.scenario`), starts one
in-process ArduCopter simulator and one ``mapof-service run`` process per drone plus a GCS
(:mod:`.fleet`), shows progress (:mod:`.progress`), and at the end summarises the flight recorder
logs (:mod:`.summary`) and draws them (:mod:`.plot`).
"""
