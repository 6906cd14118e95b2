"""Hermetic tests: the calibration cache and hypothesis's folder live in session temporary
folders, and every test runs in its own temporary working directory.

Tiers: every test in ``tests/physics/``, and every test of an ``sma-*`` scenario (its id
names one), is marked ``physics`` here; any other test that runs MuJoCo carries the mark
itself. ``pytest -m "not physics"`` then passes where MuJoCo
cannot be imported (``.ci/run`` checks it with MuJoCo blocked).
"""
import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

PHYSICS_FOLDER = Path(__file__).parent / "physics"


def pytest_ignore_collect(collection_path, config):
    """Under ``-m "not physics"`` the physics folder is not even imported (it imports MuJoCo)."""
    if re.fullmatch(r"\s*not\s+physics\s*(and\s.*)?", config.getoption("markexpr") or "") and (
            collection_path == PHYSICS_FOLDER or PHYSICS_FOLDER in collection_path.parents):
        return True
    return None


def pytest_collection_modifyitems(items):
    for item in items:
        if PHYSICS_FOLDER in Path(item.fspath).parents or "sma-" in item.name:
            item.add_marker(pytest.mark.physics)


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


#: hypothesis keeps a folder (examples, the unicode tables st.text builds at import): a
#: temporary one, set before any test module imports hypothesis, removed at the end
HYPOTHESIS_HOME = tempfile.mkdtemp(prefix="smamuscle-hypothesis-")
os.environ["HYPOTHESIS_STORAGE_DIRECTORY"] = HYPOTHESIS_HOME


@pytest.fixture(scope="session", autouse=True)
def hypothesis_home():
    yield HYPOTHESIS_HOME
    shutil.rmtree(HYPOTHESIS_HOME, ignore_errors=True)


@pytest.fixture(autouse=True)
def in_temporary_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)


@pytest.fixture
def rng():
    return np.random.default_rng(20090610)
