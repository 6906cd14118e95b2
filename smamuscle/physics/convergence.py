"""Step-size convergence of each scene: the study behind the default ``physics_step_s``.

Each scene runs two seeded open-loop schedules (:data:`PATTERNS`) on a small bundle, at a
fine reference step and at the candidate steps, and compares the measured output at
every control period:

- ``random``: a broadcast drawn every control period, so units switch at random, a few
  at a time (as the golden traces do);
- ``together``: every unit switches at once, heated for :data:`TOGETHER_PERIODS` control
  periods, then off for as many, repeated. The broadcast p_RC = 1, p_CR = 0 moves every
  relaxed unit of the refractory model (:func:`~smamuscle.markov.refractory`) to C1, and
  the forced chain C1 → C2 → C carries them on together (its heater on throughout);
  p_RC = 0, p_CR = 1 moves them all on from C to R1 → R2 → R (heater off). A probability
  of 0 or 1 is a deterministic draw, so every unit is in the same state at every period.
  This is the hardest case for a step: the whole bundle transforms in the same steps.

A step passes a pattern when the output stays within :data:`TOLERANCE` of that pattern's
reference: 0.5 % of the reference's largest force (force output), 0.01 mm (lift) or 0.1°
(a joint's angle, a fifth of its ±0.5° settling band); a step passes when it passes every
pattern. A joint drives both bundles: the extensor gets its own random draws, and heats
while the flexor cools in ``together``. The default of a scene is the largest candidate within
:data:`TOLERANCE_MARGIN` of the tolerance under every pattern, all smaller candidates too (a
wire other than the default, one fitted to measured loops, may need the rest), and keeps a
10 % margin to the stable limit (2/ω of
the scene's fastest mode with the scenarios' 50 units, computed for nominal wires: stiffer
units and guide friction eat into it).

    python -m smamuscle.physics.convergence       # every candidate step, then the README's table
"""
from __future__ import annotations

import numpy as np

from .. import markov
from ..plant import run_seeds
from .plant import PhysicsPlant
from .rigs import RIGS, rig, rig_parameters

REFERENCE_STEP_S = 0.0005
#: candidate steps (s), each a divisor of every rig's control period
CANDIDATE_STEPS_S = (0.001, 0.002, 0.003, 0.004, 0.005, 0.006, 0.01, 0.015, 0.02, 0.03, 0.05, 0.1)
#: the fraction of the stable limit a default may use
STABLE_MARGIN = 0.9
#: the fraction of the tolerance a default may use under each pattern
TOLERANCE_MARGIN = 0.8
#: output unit -> (tolerance, relative to the largest |output| of the reference?)
TOLERANCE = {"N": (0.005, True), "mm": (0.01, False), "deg": (0.1, False)}
N_UNITS, N_PERIODS, SEED = 8, 12, 2009
#: the bundle the stable limit is computed for: the scenarios' default n_units
DEFAULT_UNITS = 50
#: the study's open-loop schedules (see the module docstring)
PATTERNS = ("random", "together")
#: control periods the ``together`` pattern heats every unit, then keeps all off: one more
#: than the refractory model's delay states, so every unit runs each forced chain to its end
TOGETHER_PERIODS = 3
#: the agent model of the study's bundle
AGENT_MODEL = markov.refractory()


def schedule(pattern: str, bundle: int = 0) -> np.ndarray:
    """The broadcasts ``(N_PERIODS, 2)``, (p_RC, p_CR), of one of :data:`PATTERNS` to bundle
    ``bundle``: a joint's extensor (bundle 1) gets its own draws, or, ``together``, heats
    while the flexor cools, so that every unit of both bundles switches at once."""
    if pattern == "random":
        return np.random.default_rng(SEED + bundle).uniform(0.0, 0.6, size=(N_PERIODS, 2))
    if pattern == "together":
        heated = (np.arange(N_PERIODS) // TOGETHER_PERIODS + bundle) % 2 == 0
        return np.where(heated[:, None], [1.0, 0.0], [0.0, 1.0])
    raise ValueError(f"unknown pattern {pattern!r}; valid patterns: {', '.join(PATTERNS)}")


def trace(scene: str, physics_step_s: float, patterns=PATTERNS) -> dict[str, np.ndarray]:
    """The measured output at the end of every control period of each pattern's schedule,
    ``{pattern: (N_PERIODS,)}``. The patterns are runs of one plant with the same seed, so
    the same wires (a run's trace does not depend on the others in its batch)."""
    the_rig = rig(scene, rig_parameters(scene).with_values(physics_step_s=physics_step_s))
    plant = PhysicsPlant(agent_model=AGENT_MODEL, n_units=N_UNITS, rig=the_rig, n_threads=1)
    plant.reset(run_seeds(SEED, [0] * len(patterns)))
    bundles = range(len(plant.bundle_names))
    commands = np.stack([np.concatenate([schedule(p, b) for b in bundles], axis=1) for p in patterns], axis=1)
    rows = []
    for command in commands:
        plant.advance(command)
        rows.append(plant.measure())
    out = np.array(rows)
    return {p: out[:, k] for k, p in enumerate(patterns)}


def _candidate_trace(scene: str, physics_step_s: float) -> dict[str, np.ndarray | str]:
    """:func:`trace`, with a pattern whose physics fails at this step (the plant's
    RuntimeError: diverged, or a MuJoCo warning) given as the error's text instead."""
    out: dict[str, np.ndarray | str] = {}
    try:
        out.update(trace(scene, physics_step_s))
        return out
    except RuntimeError:
        pass
    for p in PATTERNS:
        try:
            out[p] = trace(scene, physics_step_s, (p,))[p]
        except RuntimeError as failure:
            out[p] = str(failure)
    return out


def _dividing(scene: str) -> list[float]:
    """The candidate steps that divide ``scene``'s control period."""
    period = rig_parameters(scene).control_period_s
    return [dt for dt in CANDIDATE_STEPS_S if abs(period / dt - round(period / dt)) <= 1e-9]


def _unit(scene: str) -> str:
    return RIGS[scene].unit


def stable_limit_s(scene: str) -> float:
    """2/ω of the scene's fastest mode with its scenarios' default bundle (N = 50: the bench
    rigs' limit does not depend on N, the joint's falls as 1/√N, its link being fixed)."""
    the_rig = rig(scene, rig_parameters(scene).with_values(physics_step_s=REFERENCE_STEP_S))
    return PhysicsPlant(agent_model=AGENT_MODEL, n_units=DEFAULT_UNITS, rig=the_rig).bundle.stable_step_s


def study(scene: str, echo=None) -> list[dict]:
    """One row per candidate step within the stable margin: the step, and per pattern
    (``row["patterns"][pattern]``) the worst deviation (in the output's unit and as a
    fraction of the tolerance) and whether it passes; ``passes``: under every pattern."""
    reference, limit, unit = trace(scene, REFERENCE_STEP_S), stable_limit_s(scene), _unit(scene)
    tolerance, relative = TOLERANCE[unit]
    scale = {p: tolerance * (np.max(np.abs(r)) if relative else 1.0) for p, r in reference.items()}
    rows = []
    for dt in _dividing(scene):
        if dt > STABLE_MARGIN * limit:
            continue
        candidate, patterns = _candidate_trace(scene, dt), {}
        for p in PATTERNS:
            if isinstance(candidate[p], str):           # the physics failed at this step
                patterns[p] = {"worst": np.inf, "of_tolerance": np.inf, "passes": False, "period": None,
                               "failure": candidate[p]}
                continue
            deviation = np.abs(candidate[p] - reference[p])
            worst = float(np.max(deviation))
            patterns[p] = {"worst": worst, "of_tolerance": worst / scale[p], "passes": worst <= scale[p],
                           "period": int(np.argmax(deviation)), "failure": None}
        rows.append({"scene": scene, "physics_step_s": dt, "unit": unit, "patterns": patterns,
                     "passes": all(v["passes"] for v in patterns.values())})
        if echo:
            echo(rows[-1])
    return rows


def _in_hand(row: dict, pattern: str) -> bool:
    """Whether ``row``'s step keeps :data:`TOLERANCE_MARGIN` of the tolerance under ``pattern``."""
    return row["patterns"][pattern]["of_tolerance"] <= TOLERANCE_MARGIN


def chosen_step_s(rows: list[dict], pattern: str | None = None) -> float | None:
    """The largest step of a study within :data:`TOLERANCE_MARGIN` of the tolerance, all
    smaller candidates too: under every pattern, or under ``pattern`` alone."""
    best = None
    for row in rows:
        if not all(_in_hand(row, p) for p in (PATTERNS if pattern is None else (pattern,))):
            break
        best = row["physics_step_s"]
    return best


def _limit_text(limit: float) -> str:
    if not np.isfinite(limit):
        return "none (no degree of freedom)"
    return f"{limit * 1e3:.2f} ms ({2.0 / limit:.0f} rad/s)"


def _cell(row: dict, pattern: str, digits: int) -> str:
    """One pattern's worst deviation at a row's step: value, share of the tolerance, verdict."""
    v = row["patterns"][pattern]
    if v["failure"]:
        return "diverged (fails)"
    verdict = "" if _in_hand(row, pattern) else ", fails" if not v["passes"] else \
        f", past the {TOLERANCE_MARGIN * 100:.0f} % margin"
    share = f"{v['of_tolerance'] * 100:.0f} %{verdict}"
    return f"{v['worst']:#.{digits}g} {row['unit']} ({share})"


def row_line(row: dict, limit: float) -> str:
    """A line of the whole study's table: one candidate step of one scene."""
    cells = " | ".join(_cell(row, p, 4) for p in PATTERNS)
    return (f"| {row['scene']} | {_limit_text(limit)} | {row['physics_step_s'] * 1e3:g} ms | {cells} | "
            f"{'yes' if row['passes'] else 'no'} |")


def summary_line(scene: str, rows: list[dict], limit: float) -> str:
    """The README's line of ``scene``: its chosen step, the deviation there under each
    pattern, and why the next candidate is not chosen."""
    chosen = chosen_step_s(rows)
    here = [r for r in rows if r["physics_step_s"] == chosen]
    deviations = " | ".join(_cell(here[0], p, 2) if here else "-" for p in PATTERNS)
    later = [r for r in rows if chosen is None or r["physics_step_s"] > chosen]
    beyond = [dt for dt in _dividing(scene) if chosen is None or dt > chosen]
    if later:
        failing = [p for p in PATTERNS if not _in_hand(later[0], p)]
        next_text = f"{later[0]['physics_step_s'] * 1e3:g} ms: " + ", ".join(
            f"{p} {_cell(later[0], p, 2)}" for p in failing)
    else:
        next_text = f"{beyond[0] * 1e3:g} ms: past the {(1 - STABLE_MARGIN) * 100:.0f} % margin" if beyond else "none"
    step = f"{chosen * 1e3:g} ms" if chosen else "none"
    return f"| {scene} | {_limit_text(limit)} | {step} | {deviations} | {next_text} |"


def main() -> None:
    """The whole study (every candidate step, as it runs), then the README's table."""
    print("| scene | stable limit | step | " + " | ".join(f"{p}: worst deviation" for p in PATTERNS) + " | passes |")
    print("|---|---|---" + "|---" * len(PATTERNS) + "|---|")
    studies = {}
    for scene in RIGS:
        limit = stable_limit_s(scene)
        studies[scene] = limit, study(scene, echo=lambda row, limit=limit: print(row_line(row, limit), flush=True))
    print()
    print("| scene | stable limit | default step | " + " | ".join(f"worst deviation there, {p}" for p in PATTERNS)
          + " | next candidate |")
    print("|---|---|---" + "|---" * len(PATTERNS) + "|---|")
    for scene, (limit, rows) in studies.items():
        print(summary_line(scene, rows, limit))


if __name__ == "__main__":
    main()
