"""The live twin: the runtime stepping a rig in real time, its REST API, its zenoh publishers
(telemetry, external io, announcer) and the in-process link the dashboard uses."""
