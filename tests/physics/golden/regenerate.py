"""Rewrite the golden physics traces. Run only after a deliberate physics change:

    python tests/physics/golden/regenerate.py
"""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from golden_runs import SCENES, path, run  # noqa: E402

if __name__ == "__main__":
    for scene in SCENES:
        np.savez_compressed(path(scene), **run(scene))
        print(f"wrote {path(scene)}")
