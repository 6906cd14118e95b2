"""Fig. 7: settling-step histograms of both paper policies over many seeded runs.

    python scenarios/fig7_settling_histograms.py [--runs 10000] [--seed S] [--out DIR]

Writes fig7_settling_histograms.png and fig7_settling_statistics.json.
"""
import argparse
import json
from pathlib import Path

from smamuscle import scenario
from smamuscle.cli import positive_int, seed_number
from smamuscle.figures import plot_histograms
from smamuscle.montecarlo import montecarlo

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=positive_int, default=10_000)
    parser.add_argument("--seed", type=seed_number, default=0)
    parser.add_argument("--out", type=Path, default=Path("out"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    summaries = {name: montecarlo(scenario.load(name), args.runs, seed=args.seed)
                 for name in ("paper-two-state", "paper-kalman")}
    plot_histograms(summaries, args.out / "fig7_settling_histograms.png")
    statistics = {name: {k: s[k] for k in ("runs", "seed", "n_steps", "settling_step", "histogram")}
                  for name, s in summaries.items()}
    (args.out / "fig7_settling_statistics.json").write_text(json.dumps(statistics, indent=1))
    for name, s in summaries.items():
        print(name, s["settling_step"])
