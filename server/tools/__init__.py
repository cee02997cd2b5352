"""The batch side and the clients: experiments, sweeps, reproductions, the recorder, the
controller client and the network commands (``ls``, ``router``)."""
