"""Example external controllers (``python -m server.examples.<name> --help``)."""
