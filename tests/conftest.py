"""Hermetic tests: the calibration cache lives in a session temporary folder, and every test
runs in its own temporary working directory (MuJoCo, for one, writes its log there)."""
import os

import numpy as np
import pytest


@pytest.fixture(scope="session", autouse=True)
def calibration_cache(tmp_path_factory):
    """Point ``SMAMUSCLE_CACHE`` (also seen by subprocesses) at a temporary folder."""
    folder = tmp_path_factory.mktemp("calibration-cache")
    previous = os.environ.get("SMAMUSCLE_CACHE")
    os.environ["SMAMUSCLE_CACHE"] = str(folder)
    yield folder
    if previous is None:
        os.environ.pop("SMAMUSCLE_CACHE", None)
    else:
        os.environ["SMAMUSCLE_CACHE"] = previous


@pytest.fixture(autouse=True)
def in_temporary_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)


@pytest.fixture
def rng():
    return np.random.default_rng(20090610)
