"""Where the sine's tracking error comes from: the part every run shares and the part that
differs from run to run.

    python scenarios/joint_sine_error.py [--runs 10] [--seed 0] [--set NAME=VALUE ...]

Runs 0..runs-1 of `sma-joint-sine` (with any --set) and splits their angle error
(smamuscle.metrics.error_split, unbiased in the number of runs): the shared part, the
controller's systematic error, and the spread, each run's departure from it, from the
random recruitment; shared² + spread² is the runs' mean squared error (unless the shared part
comes out 0). The runs' mean error is then taken apart by frequency
(smamuscle.metrics.harmonics): its offset, its RMS at the sine's first five harmonics (odd
ones come from a response that is odd-symmetric in the angle, such as the wires' hysteresis
loop), and the RMS of the rest (other frequencies, the start-up, and the 1/N of the spread
that the mean of N runs still carries). Writes out/joint_sine_error.json.
"""
import argparse
import json
from pathlib import Path

import numpy as np

from smamuscle import catalog, metrics
from smamuscle.errors import ConfigError
from smamuscle.simulate import simulate

ORDERS = (1, 2, 3, 4, 5)


def split(trace, frequency_Hz: float) -> dict:
    """The error split of a ``trace`` of several runs of a sine of ``frequency_Hz``."""
    shared, spread = metrics.error_split(trace.true_output, trace.y_ref)
    period_steps = 1.0 / (frequency_Hz * trace.metadata["control_period_s"])
    mean_error = metrics.error(trace.true_output, trace.y_ref).mean(axis=1)
    orders = [h for h in ORDERS if h < period_steps / 2]
    offset, amplitudes, rest = metrics.harmonics(mean_error, period_steps, orders)
    return {"rms_error_deg": trace.rms_error().tolist(), "mean_rms_error_deg": float(trace.rms_error().mean()),
            "shared_deg": shared, "spread_deg": spread, "harmonic_orders": orders,
            "mean_error_offset_deg": offset, "mean_error_harmonics_rms_deg": (amplitudes / np.sqrt(2)).tolist(),
            "mean_error_rest_rms_deg": rest}


def run(runs: int, seed: int, settings) -> dict:
    scenario = catalog.load("sma-joint-sine").with_settings(settings)
    trace = simulate(scenario, seed=seed, runs=range(runs))
    return {"runs": runs, "seed": seed, "settings": list(settings),
            **split(trace, scenario.parameters.frequency_Hz)}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    args = parser.parse_args()
    if args.runs < 2 or args.seed < 0:
        parser.error("--runs must be >= 2 (the spread needs two runs) and --seed >= 0")
    try:
        result = run(args.runs, args.seed, args.set)
    except ConfigError as problem:
        parser.error(str(problem))
    print(f"sma-joint-sine, runs 0-{args.runs - 1} of seed {args.seed}: "
          f"mean RMS error {result['mean_rms_error_deg']:.3f} deg")
    print(f"  shared by every run: {result['shared_deg']:.3f} deg RMS")
    print(f"  run to run:          {result['spread_deg']:.3f} deg RMS")
    harmonics = ", ".join(f"{h}: {a:.3f}" for h, a in zip(result["harmonic_orders"],
                                                          result["mean_error_harmonics_rms_deg"]))
    print(f"  the runs' mean error: offset {result['mean_error_offset_deg']:.3f} deg; RMS at the harmonics "
          f"{harmonics} deg; the rest {result['mean_error_rest_rms_deg']:.3f} deg")
    out = Path("out")
    out.mkdir(exist_ok=True)
    (out / "joint_sine_error.json").write_text(json.dumps(result, indent=1))
    print("wrote out/joint_sine_error.json")
