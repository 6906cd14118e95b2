"""Regenerate the golden Rerun recording ``paper_kalman_seed0.rrd``.

Run only when the recording layout changes on purpose, then review the diff of
``rerun rrd print`` before committing::

    cd /work/main && PYTHONPATH=. python tests/golden/regenerate.py

The golden is run 0 of ``paper-kalman`` with seed 0 for ``GOLDEN_STEPS`` steps, with
the wall-clock timelines off; ``tests/unit/test_record.py`` re-records it and compares
with ``rerun rrd compare`` (ignoring the ``versions`` property).
"""
from __future__ import annotations

from pathlib import Path

GOLDEN = Path(__file__).with_name("paper_kalman_seed0.rrd")
GOLDEN_SCENARIO, GOLDEN_SEED, GOLDEN_RUN, GOLDEN_STEPS = "paper-kalman", 0, 0, 40


def write(path: Path) -> None:
    """Record the golden run to ``path``."""
    from smamuscle import recording, scenario
    recording.record_run(scenario.load(GOLDEN_SCENARIO), GOLDEN_SEED, GOLDEN_RUN, path=path,
                      n_steps=GOLDEN_STEPS)


if __name__ == "__main__":
    write(GOLDEN)
    print(f"wrote {GOLDEN} ({GOLDEN.stat().st_size / 1024:.0f} KiB)")
