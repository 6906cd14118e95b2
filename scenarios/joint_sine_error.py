"""Where the sine's tracking error comes from: the part every run shares and the part that
differs from run to run.

    python scenarios/joint_sine_error.py [--runs 10] [--seed 0] [--set NAME=VALUE ...]

Runs 0..runs-1 of `sma-joint-sine` (with any --set) and splits their angle error
(smamuscle.metrics.error_split): the common part is the RMS of the runs' mean error at each
step, the controller's systematic error, with its amplitude at the sine's first five
harmonics (odd ones come from a nonlinearity symmetric in the angle, such as the wires'
hysteresis); the spread is the RMS of each run's departure from that mean, from the random
recruitment. common² + spread² is the runs' mean squared error. Writes out/joint_sine_error.json.
"""
import argparse
import json
from pathlib import Path

from smamuscle import catalog, metrics
from smamuscle.simulate import simulate


def split(runs: int, seed: int, settings) -> dict:
    scenario = catalog.load("sma-joint-sine").with_settings(settings)
    trace = simulate(scenario, seed=seed, runs=range(runs))
    common, spread = metrics.error_split(trace.true_output, trace.y_ref)
    p = scenario.parameters
    period_steps = 1.0 / (p.frequency_Hz * trace.metadata["control_period_s"])
    mean_error = metrics.error(trace.true_output, trace.y_ref).mean(axis=1)
    return {"runs": runs, "seed": seed, "settings": list(settings),
            "rms_error_deg": trace.rms_error().tolist(), "mean_rms_error_deg": float(trace.rms_error().mean()),
            "common_deg": common, "spread_deg": spread,
            "common_harmonics_deg": metrics.harmonics(mean_error, period_steps).tolist()}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    args = parser.parse_args()
    if args.runs < 2 or args.seed < 0:
        parser.error("--runs must be >= 2 (the spread needs two runs) and --seed >= 0")
    try:
        result = split(args.runs, args.seed, args.set)
    except ValueError as problem:              # a bad --set (smamuscle.errors.ConfigError)
        parser.error(str(problem))
    print(f"sma-joint-sine, runs 0-{args.runs - 1} of seed {args.seed}: "
          f"mean RMS error {result['mean_rms_error_deg']:.3f} deg")
    print(f"  common to every run: {result['common_deg']:.3f} deg RMS; at the harmonics 1-5: "
          + ", ".join(f"{a:.3f}" for a in result["common_harmonics_deg"]) + " deg")
    print(f"  run to run:          {result['spread_deg']:.3f} deg RMS")
    out = Path("out")
    out.mkdir(exist_ok=True)
    (out / "joint_sine_error.json").write_text(json.dumps(result, indent=1))
    print("wrote out/joint_sine_error.json")
