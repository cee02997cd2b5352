import pytest

from twin import Simulator, make_rig

QUIET = {"params.sensor_noise": False}


@pytest.fixture
def quiet_sim():
    """Factory: a balls simulator without sensor noise and with extra settings."""

    def make(**settings):
        merged = {**QUIET, **{k.replace("__", "."): v for k, v in settings.items()}}
        return Simulator(make_rig("balls"), settings=merged)

    return make
