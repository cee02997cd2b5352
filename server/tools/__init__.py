"""The batch side and the clients: experiments, sweeps, reproductions, the recorder, the
controller client and the network commands (``ls``, ``router``)."""

import importlib.util
import os
import signal
import threading
import time

BATCH_EXTRA = "pip install 'maglev-twin[batch]'"


def require_batch_extra(module: str, field: str) -> None:
    """Refuse (naming ``field``) a batch feature whose library is not installed: the service's image
    and a plain ``pip install maglev-twin`` leave out the ``batch`` extra (matplotlib, Dask)."""
    if importlib.util.find_spec(module) is None:
        from twin.errors import ValidationError  # not at import: the logger loads this package, never the twin

        raise ValidationError(field, f"needs {module}, which is in the batch extra and not installed here: {BATCH_EXTRA}")


PARENT_POLL_S = 0.5
"""How often a pool worker looks whether its parent is still there."""


def pool_worker_init() -> None:
    """A pool worker's initializer: Ctrl-C (sent to the whole process group) is the parent's to
    handle, and the worker ends when its parent has died. A ``kill -9`` of ``serve`` left its
    experiment worker, validator and the resource tracker running under PID 1 (450-760 MB)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:  # an orphan is re-parented (to PID 1 or a subreaper)
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()
