"""Fig. 5: one run of policy 1 (two-state model, algebraic inverse, one-step look-ahead).

    python scenarios/fig5_two_state_trace.py [--seed S] [--out DIR]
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
    trace = simulate(scenario.load("paper-two-state"), seed=args.seed)
    path = args.out / "fig5_two_state.png"
    plot_trace(trace, path, "Fig. 5: two-state model, algebraic inverse, one-step look-ahead")
    print(f"settling step {trace.settling_step()[0]}, overshoot {100 * trace.overshoot()[0]:.1f} % -> {path}")
