"""Golden traces: one seeded run per scene must reproduce the stored signals.

The files are rewritten only by ``python -m tests.golden.regenerate physics``.
"""
import numpy as np
import pytest

from tests.golden.physics_runs import SCENES, differences, path, run

pytestmark = pytest.mark.physics


@pytest.mark.parametrize("scene", SCENES)
def test_golden_trace(scene):
    with np.load(path(scene)) as stored:
        expected = dict(stored)
    problems = differences(expected, run(scene))
    assert not problems, f"{scene} drifted from its golden trace " \
                         "(if intended, run python -m tests.golden.regenerate physics):\n" + "\n".join(problems)


def test_diff_is_readable():
    expected = run("isometric")
    changed = dict(expected, tension_N=expected["tension_N"] + 1e-3)
    lines = differences(expected, changed)
    assert len(lines) == 1 and lines[0].startswith("tension_N:") and "worst at period" in lines[0]
