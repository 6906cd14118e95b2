"""Figs. 5 and 6: one run of each paper policy on the Markov plant, as PNG traces.

    python scenarios/fig5_fig6_single_traces.py [--seed S] [--out DIR]

Fig. 5 is policy 1 (two-state model, algebraic inverse, one-step look-ahead);
Fig. 6 is policy 2 (six-state model, Kalman filter, K-step look-ahead).
"""
import argparse
from pathlib import Path

from smamuscle import catalog
from smamuscle.simulate import simulate
from smamuscle.viz.figures import plot_trace

FIGURES = {
    "fig5_two_state.png": ("paper-two-state", "Fig. 5: two-state model, algebraic inverse, one-step look-ahead"),
    "fig6_kalman.png": ("paper-kalman", "Fig. 6: six-state model, Kalman filter, K-step look-ahead"),
}

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="root seed (>= 0)")
    parser.add_argument("--out", type=Path, default=Path("out"), help="output directory")
    args = parser.parse_args()
    if args.seed < 0:
        parser.error(f"--seed must be >= 0, got {args.seed}")
    args.out.mkdir(parents=True, exist_ok=True)
    for file_name, (name, title) in FIGURES.items():
        trace = simulate(catalog.load(name), seed=args.seed)
        plot_trace(trace, args.out / file_name, title)
        print(f"{name}: settling step {trace.settling_step()[0]}, "
              f"overshoot {100 * trace.overshoot()[0]:.1f} % -> {args.out / file_name}")
