"""Rewrite the golden files of tests/golden. Run only after a deliberate change, from the
repository root, then review the diff before committing::

    python -m tests.golden.regenerate            # everything
    python -m tests.golden.regenerate recording  # or: physics

``recording``: ``paper_kalman_seed0.rrd``, run 0 of ``paper-kalman`` with seed 0 for
``GOLDEN_STEPS`` steps (wall-clock timelines off); ``tests/unit/test_record.py``
re-records it and compares with ``rerun rrd compare``, ignoring the ``versions``
property (review with ``rerun rrd print``). ``physics``: one ``<scene>.npz`` per scene
(:mod:`tests.golden.physics_runs`), compared by ``tests/physics/test_golden.py`` with
per-signal tolerances.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
GOLDEN = HERE / "paper_kalman_seed0.rrd"
GOLDEN_SCENARIO, GOLDEN_SEED, GOLDEN_RUN, GOLDEN_STEPS = "paper-kalman", 0, 0, 40


def write_recording(path: Path) -> None:
    """Record the golden run to ``path``."""
    from smamuscle import catalog
    from smamuscle.viz.streams import record_run
    record_run(catalog.load(GOLDEN_SCENARIO), GOLDEN_SEED, GOLDEN_RUN, path=path, n_steps=GOLDEN_STEPS)


def write_physics() -> list[Path]:
    from tests.golden import physics_runs
    written = []
    for scene in physics_runs.SCENES:
        np.savez_compressed(physics_runs.path(scene), **physics_runs.run(scene))
        written.append(physics_runs.path(scene))
    return written


if __name__ == "__main__":
    kinds = sys.argv[1:] or ["recording", "physics"]
    unknown = set(kinds) - {"recording", "physics"}
    if unknown:
        sys.exit(f"regenerate: unknown kind {sorted(unknown)[0]!r}; give recording and/or physics")
    written = []
    if "recording" in kinds:
        write_recording(GOLDEN)
        written.append(GOLDEN)
    if "physics" in kinds:
        written += write_physics()
    for path in written:
        print(f"wrote {path.relative_to(Path.cwd()) if path.is_relative_to(Path.cwd()) else path}")
