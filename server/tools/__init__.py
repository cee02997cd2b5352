"""The batch side and the clients: experiments, sweeps, reproductions, the recorder, the
controller client and the network commands (``ls``, ``router``)."""

import importlib.util

BATCH_EXTRA = "pip install 'maglev-twin[batch]'"


def require_batch_extra(module: str, field: str) -> None:
    """Refuse (naming ``field``) a batch feature whose library is not installed: the service's image
    and a plain ``pip install maglev-twin`` leave out the ``batch`` extra (matplotlib, Dask)."""
    if importlib.util.find_spec(module) is None:
        from twin.errors import ValidationError  # not at import: the logger loads this package, never the twin

        raise ValidationError(field, f"needs {module}, which is in the batch extra and not installed here: {BATCH_EXTRA}")
