"""The ``smamuscle`` command line: thin parsing around scenarios, simulate and montecarlo.

Bad arguments exit with code 2 and a one-line message. JSON and PNG outputs are
written atomically, so a failed command leaves no half-written file behind; a
``--rrd`` recording is written as the run goes, so a run that fails part-way keeps
a valid recording of what it simulated.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np


class UsageError(Exception):
    """A problem with the command's input; reported in one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(message)


def _integer_at_least(minimum: int, what: str = ""):
    """An argparse type: an integer >= minimum, with a message naming ``what``."""
    def check(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer {what}".rstrip() + f", got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{what or 'value'} must be >= {minimum}, got {value}")
        return value
    return check


positive_int = _integer_at_least(1)
seed_number = _integer_at_least(0, "seed")


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def _output(suffix: str):
    def check(text: str) -> Path:
        path = Path(text)
        if suffix and path.suffix.lower() != suffix:
            raise argparse.ArgumentTypeError(f"{text!r} should end in {suffix}")
        if not path.parent.is_dir():
            raise argparse.ArgumentTypeError(f"directory {str(path.parent)!r} does not exist; create it first")
        if path.is_dir():
            raise argparse.ArgumentTypeError(f"{text!r} is a directory; give a file name")
        if not os.access(path.parent, os.W_OK):
            raise argparse.ArgumentTypeError(f"directory {str(path.parent)!r} is not writable; choose another")
        return path
    return check


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="smamuscle", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    commands.add_parser("list", help="list the registered scenarios")

    run = commands.add_parser("run", help="simulate one run and print a summary")
    run.add_argument("scenario", help="registered name (see `smamuscle list`) or path to a scenario .py")
    run.add_argument("--seed", type=seed_number, default=0)
    run.add_argument("--run-index", type=_integer_at_least(0, "run index"), default=0,
                     help="which run of the seed's campaign")
    run.add_argument("--steps", type=positive_int, help="horizon in control steps")
    run.add_argument("--json", type=_output(".json"), help="write the trace summary as JSON")
    run.add_argument("--plot", type=_output(".png"), help="write a PNG of force and counts")
    run.add_argument("--rrd", type=_output(".rrd"), help="write a Rerun recording (open with `rerun FILE`)")
    run.add_argument("--spawn", action="store_true", help="stream the run to a native Rerun viewer")
    run.add_argument("--serve", action="store_true",
                     help="serve the run to a web viewer on http://127.0.0.1:9090 (Ctrl-C to stop)")

    mc = commands.add_parser("montecarlo", help="run many seeded runs; print settling statistics")
    mc.add_argument("scenario")
    mc.add_argument("--runs", type=positive_int, required=True)
    mc.add_argument("--seed", type=seed_number, default=0)
    mc.add_argument("--steps", type=positive_int, help="horizon in control steps")
    mc.add_argument("--batch-size", type=positive_int, default=10_000)
    mc.add_argument("--json", type=_output(".json"))
    mc.add_argument("--plot", type=_output(".png"), help="write the settling histogram")
    mc.add_argument("--rrd", type=_output(".rrd"), help="write a Rerun recording: histogram + 3 example runs")

    cal = commands.add_parser("calibrate", help="identify d, K and the force row from the SMA physics")
    cal.add_argument("--scene", choices=("isometric", "isotonic", "spring"), default="isometric")
    cal.add_argument("--control-period", type=_positive_float, help="control period in seconds")
    cal.add_argument("--json", type=_output(".json"))

    bench = commands.add_parser("bench", help="print the benchmark table")
    bench.add_argument("--runs", type=positive_int, default=10_000, help="runs per paper policy")
    return parser


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return COMMANDS[args.command](args)
    except UsageError as problem:
        print(f"smamuscle: error: {problem}", file=sys.stderr)
        return 2


def _scenario(name: str):
    from .scenario import load
    try:
        return load(name)
    except (ValueError, OSError) as problem:
        raise UsageError(str(problem)) from None
    except Exception as problem:  # a scenario script that fails to import
        raise UsageError(f"scenario script {name} failed: {type(problem).__name__}: {problem}") from None


def cmd_list(args) -> int:
    from .scenario import registry
    for name, factory in sorted(registry().items()):
        print(f"{name:24s} {factory().description}")
    return 0


def cmd_run(args) -> int:
    from .simulate import simulate
    scenario = _scenario(args.scenario)
    if args.rrd or args.spawn or args.serve:
        from .recording import record_run  # written directly: a failed run keeps its partial recording
        trace = record_run(scenario, seed=args.seed, run_index=args.run_index, path=args.rrd,
                           spawn=args.spawn, serve=args.serve, n_steps=args.steps)
    else:
        trace = simulate(scenario, seed=args.seed, runs=[args.run_index], n_steps=args.steps)
    settling, over = int(trace.settling_step()[0]), float(trace.overshoot()[0])
    print(f"{scenario.name}: seed {args.seed}, run {args.run_index}, {trace.n_steps} steps")
    print(f"  settling step {settling if settling >= 0 else 'unsettled'}, "
          f"overshoot {100 * over:.1f} %, final y {trace.y[-1, 0]:.4g} (y_ref {trace.y_ref[-1]:.4g})")
    if args.json:
        _write_json(args.json, {"scenario": scenario.name, "seed": args.seed, "run": args.run_index,
                                "settling_step": settling, "overshoot": over,
                                "y": trace.y[:, 0].tolist(), "y_ref": trace.y_ref.tolist(),
                                "metadata": trace.metadata})
    if args.rrd:
        print(f"  recording {args.rrd}: open it with `rerun {args.rrd}`")
    if args.plot:
        from .figures import plot_trace
        _atomic(args.plot, lambda tmp: plot_trace(trace, tmp))
    return 0


def cmd_montecarlo(args) -> int:
    from .montecarlo import montecarlo
    scenario = _scenario(args.scenario)
    summary = montecarlo(scenario, args.runs, seed=args.seed, batch_size=args.batch_size,
                         n_steps=args.steps, progress=True)
    s = summary["settling_step"]
    print(f"{scenario.name}: {args.runs} runs, seed {args.seed}, horizon {summary['n_steps']} steps, "
          f"{summary['wall_time_s']:.2f} s")
    print(f"  settling step: median {_fmt(s['median'], 'g')}, mean {_fmt(s['mean'])}, "
          f"p90 {_fmt(s['p90'], '.4g')}, p99 {_fmt(s['p99'], '.4g')}, max {s['max']}, "
          f"unsettled {s['unsettled']}")
    if args.json:
        _write_json(args.json, summary)
    if args.plot:
        from .figures import plot_histograms
        _atomic(args.plot, lambda tmp: plot_histograms({scenario.name: summary}, tmp))
    if args.rrd:
        from .recording import record_montecarlo
        _atomic(args.rrd, lambda tmp: record_montecarlo(summary, scenario, args.seed, tmp,
                                                        example_runs=min(3, args.runs), n_steps=args.steps))
    return 0


def cmd_calibrate(args) -> int:
    from .calibrate import calibrate
    from .markov import two_state
    from .physics_plant import OUTPUTS, PhysicsPlant
    from .physics_scenarios import N_UNITS, plant_settings
    settings = plant_settings(args.scene)
    if args.control_period:
        settings["control_period_s"] = args.control_period

    def make(model):
        return PhysicsPlant(model, N_UNITS, args.scene, **settings)
    try:
        make(two_state())
    except ValueError as problem:
        raise UsageError(str(problem)) from None
    try:
        result = calibrate(make)
    except RuntimeError as problem:
        print(f"smamuscle: calibration failed: {problem}", file=sys.stderr)
        return 1
    row = ", ".join(f"{f:.3f}" for f in result.force_row)
    print(f"scene {args.scene}, control period {result.control_period_s} s: "
          f"d_heating {result.delay_states_heating}, d_cooling {result.delay_states_cooling}, K {result.K}")
    unit = OUTPUTS[result.output]
    print(f"  output row [{row}] (paper: {list(result.paper_force_row)}), "
          f"one contracted unit {result.unit_output:.4g} {unit} of {result.output}")
    if args.json:
        _write_json(args.json, result.as_dict())
    return 0


def cmd_bench(args) -> int:
    from .bench import run_benchmarks
    run_benchmarks(runs=args.runs)
    return 0


COMMANDS = {"list": cmd_list, "run": cmd_run, "montecarlo": cmd_montecarlo,
            "calibrate": cmd_calibrate, "bench": cmd_bench}


def _fmt(value, spec=".3f"):
    return "n/a" if value is None else format(value, spec)


def _write_json(path: Path, payload: dict) -> None:
    def write(tmp):
        with open(tmp, "w") as f:
            json.dump(payload, f, indent=1, default=_json_default)
    _atomic(path, write)


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot write {type(value).__name__} to JSON")


def _atomic(path: Path, write) -> None:
    """Write via a temporary file in the same directory, then rename into place."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


if __name__ == "__main__":
    sys.exit(main())
