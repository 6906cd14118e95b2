"""Identify the augmented agent model (Fig. 4, eq 24) from the SMA physics.

Every unit of a physics plant is commanded to contract (p_RC = 1) and held for
``hold_periods`` control periods, then to relax (p_CR = 1) and held again. From the
per-unit wire tensions at the end of each period:

- unit force F_c: mean tension of a fully contracted unit; cold force f_R likewise;
- heating delay d_h: the periods before the mean force is within ``tolerance`` · F_c
  of F_c, minus one (the paper's C1..C_dh are the periods still rising); cooling
  delay d_c likewise towards f_R; K = max(d_h, d_c) + 1 (eq 29);
- force row (in units of F_c): [f_R, h_1..h_dh, 1, c_1..c_dc], with h_k, c_k the mean
  force k periods into heating or cooling, and its per-state variance across units
  (manufacturing variability), the r_j of eq 17.
"""
from __future__ import annotations

import functools
import hashlib
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from . import markov
from .markov import PAPER_FORCE_ROW
from .plant import run_seeds

TOLERANCE = 0.05


@dataclass(frozen=True)
class Calibration:
    scene: str
    control_period_s: float
    delay_states_heating: int
    delay_states_cooling: int
    K: int
    force_row: tuple[float, ...]
    force_row_variance: tuple[float, ...]
    unit_force_N: float
    tolerance: float
    heating_curve: tuple[float, ...]
    cooling_curve: tuple[float, ...]
    paper_force_row: tuple[float, ...] = PAPER_FORCE_ROW

    def agent_model(self, in_newtons: bool = True) -> markov.AgentModel:
        """The identified refractory model; its force row in N (or in unit forces)."""
        scale = self.unit_force_N if in_newtons else 1.0
        return markov.refractory(self.delay_states_heating, self.delay_states_cooling,
                                 tuple(scale * f for f in self.force_row))

    def as_dict(self) -> dict:
        return asdict(self)


def _first_settled(curve: np.ndarray, final: float, band: float) -> int:
    """Index of the first period from which the curve stays within band of final."""
    outside = np.flatnonzero(np.abs(curve - final) > band)
    return 0 if outside.size == 0 else int(outside[-1]) + 1


def calibrate(plant_factory, hold_periods: int = 12, n_runs: int = 2, seed: int = 0,
              tolerance: float = TOLERANCE) -> Calibration:
    """Drive ``plant_factory(agent_model)`` with contract/relax commands; see module doc."""
    plant = plant_factory(markov.two_state())
    plant.reset(run_seeds(seed, range(n_runs)))
    tensions = []
    for command in ([1.0, 0.0], [0.0, 1.0]):
        for _ in range(hold_periods):
            plant.advance(np.tile(command, (n_runs, 1)))
            tensions.append(plant.unit_signals()["tension_N"].ravel())
    tensions = np.array(tensions)                       # (2 * hold, n_runs * n_units)
    heating, cooling = tensions[:hold_periods], tensions[hold_periods:]
    unit_force, cold = heating[-1].mean(), cooling[-1].mean()
    band = tolerance * unit_force
    n_heat = _first_settled(heating.mean(axis=1), unit_force, band)
    n_cool = _first_settled(cooling.mean(axis=1), cold, band)
    if n_heat >= hold_periods - 1 or n_cool >= hold_periods - 1:
        raise RuntimeError("the unit force did not settle within the calibration hold; "
                           "raise hold_periods or the control period")
    stages = [cooling[-1]] + list(heating[:n_heat]) + [heating[-1]] + list(cooling[:n_cool])
    row = [s.mean() / unit_force for s in stages]
    variance = [s.var() / unit_force ** 2 for s in stages]
    d_heat, d_cool = n_heat, n_cool
    return Calibration(
        scene=plant.scene, control_period_s=plant.control_period_s,
        delay_states_heating=d_heat, delay_states_cooling=d_cool,
        K=max(d_heat, d_cool) + 1,
        force_row=tuple(round(float(f), 6) for f in row),
        force_row_variance=tuple(float(v) for v in variance),
        unit_force_N=float(unit_force), tolerance=tolerance,
        heating_curve=tuple(float(f) for f in heating.mean(axis=1) / unit_force),
        cooling_curve=tuple(float(f) for f in cooling.mean(axis=1) / unit_force),
    )


def _cache_dir() -> Path:
    return Path(os.environ.get("SMAMUSCLE_CACHE", Path.home() / ".cache" / "smamuscle"))


def _physics_fingerprint() -> str:
    """Hash of every source the calibration depends on, so an edit invalidates the cache."""
    from . import mjcf
    here = Path(__file__).parent
    sources = [here / f for f in ("sma.py", "wire.py", "physics_plant.py", "mjcf.py", "calibrate.py",
                                  "markov.py", "ensemble.py", "plant.py")]
    sources += sorted(Path(str(mjcf.models_dir())).glob("*.xml"))
    digest = hashlib.sha256()
    for source in sources:
        digest.update(source.read_bytes())
    return digest.hexdigest()


@functools.lru_cache(maxsize=None)
def cached_calibration(key: str, plant_factory) -> Calibration:
    """Calibrate once per parameter set and code version: in memory, and on disk
    under ``$SMAMUSCLE_CACHE`` (default ``~/.cache/smamuscle``)."""
    key = hashlib.sha256((key + _physics_fingerprint()).encode()).hexdigest()[:16]
    path = _cache_dir() / f"calibration-{key}.json"
    try:
        return Calibration(**{k: tuple(v) if isinstance(v, list) else v
                              for k, v in json.loads(path.read_text()).items()})
    except (OSError, ValueError, TypeError):
        pass
    result = calibrate(plant_factory)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(result.as_dict(), indent=1))
        tmp.replace(path)
    except OSError:
        pass
    return result
