import pytest

from evofeat.config import load_config

TINY = {
    ("run", "steps"): 700,
    ("es", "sample_size"): 3,
    ("eval", "max_steps"): 40,
    ("eval", "post_episodes"): 2,
    ("policy", "normalize_fraction"): 0.5,
    ("parallel", "backend"): "serial",
}


@pytest.fixture
def tiny_config():
    """A walker2d run of a few generations with short episodes: seconds, not minutes."""

    def make(**changes):
        overrides = dict(TINY)
        overrides.update({tuple(k.split("__")): v for k, v in changes.items()})
        return load_config(None, overrides)

    return make
