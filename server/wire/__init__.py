"""What two processes must agree on: the zenoh keys, the session set-up, the messages and their
JSON Schemas, the sample ring, the CSV format and discovery. No runtime, FastAPI or viser here:
a logger, a dashboard elsewhere or a controller in another language depend on this alone."""
