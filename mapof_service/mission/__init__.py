"""The asyncio companion service: state machine, control loop, failsafes, flight recorder."""
