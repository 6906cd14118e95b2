"""Fig. 7: settling-step histograms of both paper policies over many seeded runs.

    python scenarios/fig7_settling_histograms.py [--runs 10000] [--seed S] [--out DIR]

Writes fig7_settling_histograms.png and fig7_settling_statistics.json.
"""
import argparse
import json
from pathlib import Path

from smamuscle import catalog
from smamuscle.montecarlo import montecarlo
from smamuscle.viz.figures import plot_histograms

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10_000, help="runs per policy (>= 1)")
    parser.add_argument("--seed", type=int, default=0, help="root seed (>= 0)")
    parser.add_argument("--out", type=Path, default=Path("out"), help="output directory")
    args = parser.parse_args()
    if args.runs < 1 or args.seed < 0:
        parser.error(f"--runs must be >= 1 and --seed >= 0, got {args.runs} and {args.seed}")
    args.out.mkdir(parents=True, exist_ok=True)
    results = {name: montecarlo(catalog.load(name), args.runs, seed=args.seed)
               for name in ("paper-two-state", "paper-kalman")}
    plot_histograms(results, args.out / "fig7_settling_histograms.png")
    statistics = {name: {k: r.to_json()[k] for k in ("runs", "seed", "horizon_steps", "settling_step", "histogram")}
                  for name, r in results.items()}
    (args.out / "fig7_settling_statistics.json").write_text(json.dumps(statistics, indent=1))
    for name, r in results.items():
        print(name, r.settling_statistics)
