"""Fig. 6: one run of policy 2 (six-state model, Kalman filter, K-step look-ahead).

    python scenarios/fig6_kalman_trace.py [--seed S] [--out DIR]
"""
import argparse
from pathlib import Path

from smamuscle import scenario
from smamuscle.figures import plot_trace
from smamuscle.simulate import simulate

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("out"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    trace = simulate(scenario.load("paper-kalman"), seed=args.seed)
    path = args.out / "fig6_kalman.png"
    plot_trace(trace, path, "Fig. 6: six-state model, Kalman filter, K-step look-ahead")
    print(f"settling step {trace.settling_step()[0]}, overshoot {100 * trace.overshoot()[0]:.1f} % -> {path}")
