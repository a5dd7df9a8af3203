"""Shared fixtures: the paper's model and its derived terms, built once per session."""
import pytest
from hypothesis import settings

# Property tests draw the same examples on every run (CI included): seeded, not flaky.
settings.register_profile("mkrobot", derandomize=True, deadline=None)
settings.load_profile("mkrobot")

from mkrobot.derivation.decoupling import derive
from mkrobot.model import MKModel
from mkrobot.params import RobotParams


@pytest.fixture(scope="session")
def model():
    return MKModel(RobotParams())


@pytest.fixture(scope="session")
def terms(model):
    return derive(model)
