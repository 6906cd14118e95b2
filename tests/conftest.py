"""Hermetic tests: the calibration and compiled-code cache and hypothesis's folder live in
session temporary folders, and every test runs in its own temporary working directory.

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


#: the calibrations and numba's compiled wire step (``$SMAMUSCLE_CACHE``, also seen by
#: subprocesses): a temporary folder, set before any test module imports smamuscle (a
#: module that imports the compiled kernels at collection fixes numba's cache folder then)
CACHE_HOME = tempfile.mkdtemp(prefix="smamuscle-cache-")
_USER_CACHE = os.environ.get("SMAMUSCLE_CACHE")
os.environ["SMAMUSCLE_CACHE"] = CACHE_HOME
os.environ.pop("NUMBA_CACHE_DIR", None)               # smamuscle puts it under SMAMUSCLE_CACHE


@pytest.fixture(scope="session", autouse=True)
def calibration_cache():
    """The session's ``SMAMUSCLE_CACHE`` folder, removed at the end."""
    yield Path(CACHE_HOME)
    if _USER_CACHE is None:
        os.environ.pop("SMAMUSCLE_CACHE", None)
    else:
        os.environ["SMAMUSCLE_CACHE"] = _USER_CACHE
    shutil.rmtree(CACHE_HOME, ignore_errors=True)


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
