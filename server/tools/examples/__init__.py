"""Example external controllers (``python -m server.tools.examples.<name> --help``)."""
