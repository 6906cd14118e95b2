"""The joint's stiffness against co_contraction: the deflection under a torque step.

    python scenarios/joint_stiffness.py [--co-contractions 0,0.1,0.2,0.3,0.5] [--pre-strains 2,0.5]
                                        [--mass-kg 0.05] [--at 15] [--runs 4] [--seed 0]
                                        [--set NAME=VALUE ...]

The joint holds 0° (`sma-joint-sine` with amplitude_deg 0, its 1.5 N m/rad return spring,
without the integral action, which would recruit units of its own: the wires are those
co-contraction recruits; at a 0.4 s period, where no recruitment commanded before the
load is still heating a period later) and is at rest by step `--at`
(15, 6 s; at 2 s it still settles from the first recruitment). Then a mass of
`--mass-kg` joins the link at its centre of mass (the load step, `load_step_kg`), a
torque step Δτ = Δm g r_c cos θ that turns the link down. The stiffness is Δτ over the
deflection one control period later, before the controller has answered (that period's
broadcast was chosen before the load): the stiffness of the wires as they are recruited,
in N m/rad, the spring's included. The error after the controller has answered (the run's last step, 10 steps
on) is reported beside it. Each pre-strain of `--pre-strains` (`joint_pre_strain_percent`, the
strain the wires are installed at) is a curve: at the default 2 % a heated wire, held
stretched by its antagonist, stays part-transformed, a force that hardly depends on its
length, so co-contraction adds no stiffness; at 0.5 % it recovers nearly fully and is
elastic (E_A), so each heated wire stiffens the joint. Writes
out/joint_stiffness.json and out/joint_stiffness.png.
"""
import argparse
import json
import math
from pathlib import Path

import mujoco
import numpy as np

from smamuscle import catalog
from smamuscle.errors import ConfigError
from smamuscle.physics import joint
from smamuscle.simulate import simulate

CO_CONTRACTIONS = (0.0, 0.1, 0.2, 0.3, 0.5)
PRE_STRAINS_PERCENT = (2.0, 0.5)
#: what the script sets itself, from its own flags
OWN_PARAMETERS = ("amplitude_deg", "co_contraction", "joint_pre_strain_percent", "load_step_kg", "load_step_at")


def held_joint(co_contraction: float, pre_strain_percent: float, mass_kg: float, at: int, settings):
    """The joint of the module docstring, holding 0° until the mass joins it at step ``at``."""
    return catalog.load("sma-joint-sine").with_parameters(
        angle_integral_gain_per_deg=0.0, control_period_s=0.4).with_settings(
        settings).with_parameters(
        amplitude_deg=0.0, co_contraction=co_contraction, joint_pre_strain_percent=pre_strain_percent,
        load_step_kg=mass_kg, load_step_at=at)


def stiffness(co_contraction: float, pre_strain_percent: float, mass_kg: float, at: int, runs: int, seed: int,
              settings) -> dict:
    scenario = held_joint(co_contraction, pre_strain_percent, mass_kg, at, settings)
    setup = scenario.setup()
    trace = simulate(scenario, seed=seed, runs=range(runs), setup=setup, n_steps=at + 10)
    model = setup.plant.bundle.model
    link = int(model.jnt_bodyid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint.JOINT)])
    level_torque = joint.gravity_torque_N_m(model, 0.0) * mass_kg / model.body_mass[link]   # Δm g r_c
    angle = trace.true_output                              # the load joins in the period after step `at`
    before, after = angle[at], angle[at + 1]
    torque = level_torque * np.cos(np.radians(before))
    k = torque / np.radians(before - after)
    return {"co_contraction": co_contraction, "pre_strain_percent": pre_strain_percent,
            "stiffness_N_m_per_rad": float(np.mean(k)),
            "stiffness_sd": float(np.std(k)), "deflection_deg": float(np.mean(before - after)),
            "final_error_deg": float(np.mean(np.abs(angle[-1]))), "torque_N_m": float(np.mean(torque)),
            "stiffnesses": k.tolist()}


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4), layout="constrained")
    for pre in dict.fromkeys(r["pre_strain_percent"] for r in rows):
        curve = [r for r in rows if r["pre_strain_percent"] == pre]
        ax.errorbar([r["co_contraction"] for r in curve], [r["stiffness_N_m_per_rad"] for r in curve],
                    yerr=[r["stiffness_sd"] for r in curve], fmt="o-", capsize=3,
                    label=f"wires installed at {pre:g} % strain")
    ax.legend()
    ax.set_xlabel("co_contraction (fraction of each bundle recruited)")
    ax.set_ylabel("joint stiffness (N m/rad)")
    ax.set_title("sma-joint: stiffness one period after a torque step")
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--co-contractions", default=",".join(map(str, CO_CONTRACTIONS)))
    parser.add_argument("--pre-strains", default=",".join(f"{p:g}" for p in PRE_STRAINS_PERCENT),
                        help="joint_pre_strain_percent values, one curve each")
    parser.add_argument("--mass-kg", type=float, default=0.05)
    parser.add_argument("--at", type=int, default=15, help="the control step the mass joins the link")
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    args = parser.parse_args()
    try:
        levels = [float(c) for c in args.co_contractions.split(",")]
        pre_strains = [float(p) for p in args.pre_strains.split(",")]
    except ValueError:
        parser.error(f"--co-contractions and --pre-strains must be numbers separated by commas, got "
                     f"{args.co_contractions!r} and {args.pre_strains!r}")
    if args.runs < 1 or args.seed < 0 or args.at < 1 or not (math.isfinite(args.mass_kg) and args.mass_kg > 0):
        parser.error("--runs must be >= 1, --seed >= 0, --at >= 1 and --mass-kg > 0")
    set_here = [s for s in args.set if s.split("=")[0].strip() in OWN_PARAMETERS]
    if set_here:
        parser.error(f"--set {', '.join(set_here)}: the script sets {', '.join(OWN_PARAMETERS)} itself "
                     "(--co-contractions, --pre-strains, --mass-kg, --at)")
    try:                                  # refuse a bad setting before the first run
        for pre in pre_strains:
            for c in levels:
                held_joint(c, pre, args.mass_kg, args.at, args.set)
            held_joint(levels[0], pre, args.mass_kg, args.at, args.set).setup()
    except ConfigError as problem:
        parser.error(str(problem))
    out = Path("out")
    out.mkdir(exist_ok=True)
    print("| pre-strain (%) | co_contraction | torque step (N m) | deflection after 1 period (deg) | "
          "stiffness (N m/rad) | error at the end (deg) |")
    print("|---|---|---|---|---|---|")
    rows = []
    for pre in pre_strains:
        for c in levels:
            rows.append(stiffness(c, pre, args.mass_kg, args.at, args.runs, args.seed, args.set))
            r = rows[-1]
            print(f"| {pre:g} | {c:g} | {r['torque_N_m']:.4f} | {r['deflection_deg']:.2f} | "
                  f"{r['stiffness_N_m_per_rad']:.3g} ± {r['stiffness_sd']:.2g} | {r['final_error_deg']:.2f} |",
                  flush=True)
    (out / "joint_stiffness.json").write_text(json.dumps({"runs": args.runs, "seed": args.seed, "mass_kg": args.mass_kg,
                                                          "at": args.at, "settings": args.set, "rows": rows}, indent=1))
    plot(rows, out / "joint_stiffness.png")
    print("wrote out/joint_stiffness.json and out/joint_stiffness.png")
