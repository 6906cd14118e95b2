"""The fault table of the README: settling under each fault beside the fault-free case.

    python scenarios/fault_table.py [--paper-runs 10000] [--physics-runs 500] [--seed 0]

Every fault is a scenario parameter (`smamuscle params paper-kalman`); the same rows come
from `smamuscle montecarlo paper-kalman --runs 10000 --set dead_fraction=0.2` and so on,
and scenarios/faults/ has one script per fault. The controller does not know the dead
fraction (unless it estimates it), the bias, the drift, the stuck heaters or the ambient
step; it knows the broadcast loss and the latency (controller_knows_faults, the default).
"""
import argparse

from smamuscle import catalog
from smamuscle.montecarlo import montecarlo

#: (label, paper-kalman settings, sma-kalman settings); None: the fault needs the physics
DEAD = {"dead_fraction": 0.2, "estimate_dead_fraction": True}
FAULTS = (
    ("none", {}, {}),
    ("20 % dead units", {"dead_fraction": 0.2}, {"dead_fraction": 0.2}),
    ("20 % dead units, estimated online", DEAD, DEAD),
    ("10 % broadcast loss", {"broadcast_loss": 0.1}, {"broadcast_loss": 0.1}),
    ("10 % dropout", {"dropout": 0.1}, {"dropout": 0.1}),
    ("1 period latency", {"latency_periods": 1}, {"latency_periods": 1}),
    ("bias 1 % of full scale", {"sensor_bias": 0.5}, {"sensor_bias": 0.8}),
    ("drift 0.01 % of full scale per step", {"sensor_drift_per_step": 0.005}, {"sensor_drift_per_step": 0.008}),
    ("10 % heaters stuck on", None, {"stuck_on_fraction": 0.1}),
    ("air +15 K at step 5", None, {"ambient_step_C": 15.0, "ambient_step_at": 5}),
)


def row(name: str, label: str, settings: dict, runs: int, seed: int) -> str:
    s = montecarlo(catalog.load(name).with_parameters(**settings), runs, seed=seed).settling_statistics
    cells = [s["median"], s["mean"], s["p90"], s["p99"], s["max"]]
    text = " | ".join("n/a" if v is None else f"{v:.4g}" for v in cells)
    return f"| {name} | {label} | {text} | {s['unsettled']} |"


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paper-runs", type=int, default=10_000)
    parser.add_argument("--physics-runs", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if min(args.paper_runs, args.physics_runs) < 1 or args.seed < 0:
        parser.error("runs must be >= 1 and --seed >= 0")
    print("| scenario | fault | median | mean | p90 | p99 | max | unsettled |")
    print("|---|---|---|---|---|---|---|---|")
    for name, runs, column in (("paper-kalman", args.paper_runs, 1), ("sma-kalman", args.physics_runs, 2)):
        for fault in FAULTS:
            if fault[column] is not None:
                print(row(name, fault[0], fault[column], runs, args.seed), flush=True)
