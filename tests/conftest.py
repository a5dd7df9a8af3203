"""Shared fixtures: the paper's model and its derived terms, built once per session."""
import pytest

from mkrobot.decoupling import derive
from mkrobot.model import MKModel
from mkrobot.params import RobotParams


@pytest.fixture(scope="session")
def model():
    return MKModel(RobotParams())


@pytest.fixture(scope="session")
def terms(model):
    return derive(model)
