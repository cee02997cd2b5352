"""maglev-twin's service layer: CLI, real-time runtime, REST API and zenoh telemetry."""
