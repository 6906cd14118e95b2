"""The ``smamuscle`` command line: thin parsing around scenarios, simulate and montecarlo.

Bad arguments exit with code 2 and a one-line message, a failure at run time with
code 1, Ctrl-C or SIGTERM with 130 (``--debug`` shows an unexpected error's traceback).
JSON and PNG outputs are written atomically (:mod:`smamuscle.files`), so a failed
command leaves no half-written file behind. A ``--rrd`` recording is written to a
hidden partial file beside it as the run goes and renamed into place once flushed, so
an existing file is replaced only by a finished recording; a run that fails or is
interrupted part-way still leaves a valid one, ending in an ERROR entry.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np

from .errors import CalibrationError, ConfigError, PhysicsError


class UsageError(Exception):
    """A problem with the command's input; reported in one line, exit code 2."""


class Failure(Exception):
    """Valid input that the simulation cannot serve (a calibration that fails); one line, exit 1."""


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
#: seeds are integers 0 .. 2^128 - 1 (the size of numpy's SeedSequence pool)
MAX_SEED = 2**128 - 1


def seed_number(text: str) -> int:
    """An argparse type: a seed, 0 .. MAX_SEED (a huge one is named by its size, not echoed)."""
    digits = text.strip().lstrip("+")
    if len(digits) > len(str(MAX_SEED)) and digits.isdigit():
        raise argparse.ArgumentTypeError(f"seed has {len(digits):,} digits; a seed is an integer from 0 to "
                                         f"2^128 - 1 ({MAX_SEED}, {len(str(MAX_SEED))} digits)")
    value = _integer_at_least(0, "seed")(text)
    if value > MAX_SEED:
        raise argparse.ArgumentTypeError(f"seed {value} is too large; a seed is an integer from 0 to 2^128 - 1 "
                                         f"({MAX_SEED})")
    return value


def _number(what: str, allowed: str, ok):
    """An argparse type: a float for which ``ok(value)`` holds; the messages name ``what`` and ``allowed``."""
    def check(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not ok(value):
            raise argparse.ArgumentTypeError(f"must be {allowed}, got {text}")
        return value
    return check


_positive_float = _number("a number", "a finite number > 0", lambda v: 0 < v < float("inf"))


#: bytes a temporary file's name adds to the output's (".name.<pid>.partial", ".stem.XXXXXXXX")
TEMPORARY_NAME_EXTRA = 48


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
        name_max = os.pathconf(path.parent, "PC_NAME_MAX")
        if len(path.name.encode()) + TEMPORARY_NAME_EXTRA > name_max:
            raise argparse.ArgumentTypeError(
                f"file name {path.name[:24]!r}... is too long: {len(path.name.encode())} bytes, and this folder "
                f"allows {name_max - TEMPORARY_NAME_EXTRA} (its temporary file needs {TEMPORARY_NAME_EXTRA} more)")
        return path
    return check


def _add_settings(parser) -> None:
    parser.add_argument("--set", dest="settings", action="append", default=[], metavar="NAME=VALUE",
                        help="set a scenario parameter (repeatable; see `smamuscle params SCENARIO`)")


def _add_wire_setting(parser) -> None:
    parser.add_argument("--set", dest="settings", action="append", default=[], metavar="wire=PATH",
                        help="the wire: a wire file (.toml) or a built-in name (default flexinol-100-lt); "
                        "the only setting here")


#: the stresses `wire test` runs by default, and the most it accepts
CYCLE_STRESSES_MPA, MAX_CYCLE_STRESS_MPA = (50.0, 100.0, 150.0, 200.0), 600.0


def _stresses_MPa(text: str) -> tuple[float, ...]:
    """An argparse type: stresses in MPa separated by commas, each > 0 and <= MAX_CYCLE_STRESS_MPA."""
    try:
        stresses = tuple(float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected stresses in MPa separated by commas, e.g. 50,100,150; "
                                         f"got {text!r}") from None
    for stress in stresses:
        if not 0 < stress <= MAX_CYCLE_STRESS_MPA:
            raise argparse.ArgumentTypeError(f"a stress must be > 0 and <= {MAX_CYCLE_STRESS_MPA:g} MPa (an actuator "
                                             f"wire works near 100-200 MPa), got {stress:g}")
    return stresses


_temperature_C = _number("a temperature in °C", "a temperature from -100 to 400 °C", lambda v: -100.0 <= v <= 400.0)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="smamuscle", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an unexpected error (otherwise one line)")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    commands.add_parser("list", help="list the registered scenarios")

    params = commands.add_parser("params", help="list a scenario's parameters: default, unit, range, help")
    params.add_argument("scenario", help="registered name (see `smamuscle list`) or path to a scenario .py")
    params.add_argument("--json", type=_output(".json"), help="write them as JSON")
    _add_settings(params)

    run = commands.add_parser("run", help="simulate one run and print a summary")
    run.add_argument("scenario", help="registered name (see `smamuscle list`) or path to a scenario .py")
    run.add_argument("--seed", type=seed_number, default=0)
    run.add_argument("--run-index", type=_integer_at_least(0, "run index"), default=0,
                     help="which run of the seed's campaign")
    run.add_argument("--steps", type=positive_int, help="horizon in control steps")
    run.add_argument("--json", type=_output(".json"), help="write the trace summary as JSON")
    run.add_argument("--plot", type=_output(".png"), help="write a PNG of the output and the counts")
    run.add_argument("--rrd", type=_output(".rrd"), help="write a Rerun recording (open with `rerun FILE`)")
    run.add_argument("--spawn", action="store_true", help="stream the run to a native Rerun viewer")
    run.add_argument("--serve", action="store_true",
                     help="serve the run to a web viewer on http://127.0.0.1:9090 (Ctrl-C to stop)")
    _add_settings(run)

    mc = commands.add_parser("montecarlo", help="run many seeded runs; print settling statistics")
    mc.add_argument("scenario")
    mc.add_argument("--runs", type=positive_int, required=True)
    mc.add_argument("--seed", type=seed_number, default=0)
    mc.add_argument("--steps", type=positive_int, help="horizon in control steps")
    mc.add_argument("--batch-size", type=positive_int,
                    help="runs stepped together, the same results at any size (default: for a physics scenario "
                         "10,000 wires a thread, at least 64 runs, e.g. 100 sma-joint-step runs on a worker's one "
                         "thread; else 10,000 runs)")
    mc.add_argument("--workers", type=positive_int,
                    help="worker processes (default: for a physics scenario, one per core but no more than one "
                         "per 64 runs; else 1); each runs on cores / N threads, whatever n_threads; the results "
                         "do not depend on N")
    mc.add_argument("--json", type=_output(".json"))
    mc.add_argument("--plot", type=_output(".png"), help="write the settling histogram")
    mc.add_argument("--rrd", type=_output(".rrd"), help="write a Rerun recording: histogram + 3 example runs")
    _add_settings(mc)

    cal = commands.add_parser("calibrate", help="identify d, K and the force row from the SMA physics")
    cal.add_argument("--scene", default="isometric", help="isometric (default), isotonic or spring")
    cal.add_argument("--control-period", type=_positive_float,
                     help="control period in seconds (same as --set control_period_s=...)")
    cal.add_argument("--json", type=_output(".json"))
    _add_settings(cal)

    camp = commands.add_parser("campaign", help="run a parameter sweep from a TOML file into a folder")
    camp.add_argument("file", type=Path, help="the campaign file (.toml)")
    camp.add_argument("--out", type=Path, required=True, help="the output folder (created; see --resume)")
    camp.add_argument("--resume", action="store_true", help="finish the campaign already in --out")
    camp.add_argument("--verify", action="store_true",
                      help="check a finished --out (every chunk, the summaries, the figures); run nothing")
    camp.add_argument("--yes", action="store_true",
                      help="start a campaign estimated at over an hour (asked for when stdin is a terminal)")
    where = camp.add_mutually_exclusive_group()
    where.add_argument("--workers", type=positive_int, help="local worker processes (default: one per core)")
    where.add_argument("--dask-workers", type=positive_int, metavar="N",
                       help="start a Dask LocalCluster of N workers (the dask extra)")
    where.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="join an existing Dask cluster")

    sheet = commands.add_parser("datasheet", help="the wire model beside the Flexinol 0.100 mm LT datasheet")
    sheet.add_argument("--json", type=_output(".json"), help="write the rows as JSON")
    _add_wire_setting(sheet)

    wire = commands.add_parser("wire", help="characterise a wire: `wire test` (a virtual thermal cycle), `wire fit` "
                               "(a wire fitted to measured loops)")
    wire_commands = wire.add_subparsers(dest="wire_command", required=True, parser_class=_Parser)
    test = wire_commands.add_parser(
        "test", help="heat and cool one wire at constant stresses in a furnace (ASTM E3097-style); print the "
        "transformation temperatures, the stroke and the hysteresis")
    test.add_argument("--stress-MPa", type=_stresses_MPa, default=CYCLE_STRESSES_MPA, metavar="S1,S2,...",
                      help="the dead loads, one wire each (default: 50,100,150,200)")
    test.add_argument("--from-C", type=_temperature_C, default=30.0, metavar="°C",
                      help="start and end of the cycle, below M_f at every stress (default: 30)")
    test.add_argument("--to-C", type=_temperature_C, default=140.0, metavar="°C",
                      help="top of the cycle, above A_f at every stress (default: 140)")
    test.add_argument("--rate-K-per-min", type=_positive_float, default=10.0, metavar="K/MIN",
                      help="heating and cooling rate (default: 10); the model has no rate (the furnace imposes "
                      "the temperature, eq P and eq D are rate-independent), so it sets the test's duration only")
    test.add_argument("--json", type=_output(".json"), help="write the wire, the rows and the curves as JSON")
    test.add_argument("--plot", type=_output(".png"), help="write the loops, strain against temperature")
    _add_wire_setting(test)
    fit = wire_commands.add_parser(
        "fit", help="fit a wire to measured constant-stress heating-then-cooling loops (one per file); write it as "
        "a wire file and print the fitted values and each file's residuals")
    fit.add_argument("files", nargs="+", type=Path, metavar="FILE",
                     help="one loop per file: columns temperature_C, strain, stress_MPa (or Temperature, Strain, "
                     "Stress; any case), comma or whitespace separated")
    fit.add_argument("--out", type=_output(".toml"), required=True, help="the fitted wire file to write")
    _add_wire_setting(fit)
    wire_commands.metavar = "{" + ",".join(wire_commands.choices) + "}"   # named in "required: {test,...}"

    bench = commands.add_parser("bench", help="measure the benchmark rows; print the table")
    bench.add_argument("rows", nargs="*", metavar="ROW_ID", help="only these rows (default: all, tens of minutes)")
    bench.add_argument("--quick", action="store_true", help="only the rows that take seconds (under a minute)")
    bench.add_argument("--runs", type=positive_int, default=10_000, help="runs per paper policy")
    bench.add_argument("--json", type=_output(".json"), help="write the rows and the machine as JSON")
    return parser


#: the exit code of a command whose only failure was a closed stdout (128 + SIGPIPE, as a shell reports)
CLOSED_PIPE_EXIT = 128 + signal.SIGPIPE


def main(argv=None) -> int:
    """Run a command; bad input exits 2, a failure 1, Ctrl-C 130, each with one line on
    stderr (``--debug`` shows the traceback of an unexpected error instead). A closed
    stdout (``| head``) never stops a command: its files are written, and it exits 141."""
    argv = sys.argv[1:] if argv is None else list(argv)
    os.environ.setdefault("RUST_LOG", "off")      # Rerun's own log lines: its failures are reported here
    with _ClosedPipeSafe() as stdout:
        code = _run(argv)
    return CLOSED_PIPE_EXIT if code == 0 and stdout.closed_pipe else code


def _run(argv: list[str]) -> int:
    try:
        args = build_parser().parse_args(argv)
        with _sigterm_as_interrupt():
            try:
                return COMMANDS[args.command](args)
            except SystemExit as exit_:       # scenario code that called sys.exit(): not a silent end
                raise Failure(f"{_code_of(args)} called sys.exit({exit_.code!r}) while running; "
                              "a scenario must raise an exception instead") from None
    except UsageError as problem:
        print(f"smamuscle: error: {_one_line(problem)}", file=sys.stderr)
        return 2
    except ConfigError as problem:           # input refused below a command's own checks
        print(f"smamuscle: error: {_one_line(problem)}", file=sys.stderr)
        return 2
    except Failure as problem:
        print(f"smamuscle: {_one_line(problem)}", file=sys.stderr)
        return 1
    except CalibrationError as problem:
        if "--debug" in argv:
            raise
        print(f"smamuscle: calibration failed: {_one_line(problem)}", file=sys.stderr)
        return 1
    except PhysicsError as problem:
        if "--debug" in argv:
            raise
        print(f"smamuscle: the physics failed: {_one_line(problem)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("smamuscle: interrupted", file=sys.stderr)
        return 130
    except OSError as problem:               # the machine refused a write at run time (a full disk)
        if "--debug" in argv:
            raise
        where = f" ({problem.filename})" if problem.filename else ""
        print(f"smamuscle: {_one_line(problem.strerror or problem)}{where}", file=sys.stderr)
        return 1
    except Exception as problem:
        if "--debug" in argv:
            raise
        print(f"smamuscle: failed: {type(problem).__name__}: {_one_line(problem)} (run with --debug for the "
              "traceback)", file=sys.stderr)
        return 1


def _code_of(args) -> str:
    scenario = getattr(args, "scenario", None) or getattr(args, "file", None)
    return f"the code of {scenario}" if scenario else "the command"


class _ClosedPipeSafe:
    """``sys.stdout`` while a command runs, made safe against a reader that went away: the
    first EPIPE sends the rest of the output to /dev/null and the command carries on."""

    def __init__(self):
        self.stream, self.closed_pipe = sys.stdout, False

    def __enter__(self):
        sys.stdout = self
        return self

    def __exit__(self, *exc):
        self.flush()
        sys.stdout = self.stream

    def write(self, text: str) -> int:
        if not self.closed_pipe and self.stream is not None:
            try:
                return self.stream.write(text)
            except BrokenPipeError:
                self._closed()
        return len(text)

    def flush(self) -> None:
        if not self.closed_pipe and self.stream is not None:
            try:
                self.stream.flush()
            except BrokenPipeError:
                self._closed()

    def _closed(self) -> None:
        self.closed_pipe = True
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, self.stream.fileno())     # Python's own flush at exit then finds no pipe
        os.close(devnull)

    def __getattr__(self, name):
        return getattr(self.stream, name)


def _one_line(problem) -> str:
    """The message on one line: a value the user typed may hold a newline."""
    return str(problem).replace("\r", "\\r").replace("\n", "\\n")


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """SIGTERM handled like Ctrl-C (recordings are flushed with an ERROR entry, exit 130)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt
    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _scenario(name: str, settings=()):
    """The scenario with its ``--set`` values applied; any problem is a UsageError."""
    from .catalog import load
    try:
        scenario = load(name)
    except ImportError as problem:            # a registered scenario whose extra is missing
        raise UsageError(f"scenario {name} cannot be loaded here: {problem} (install what it needs, "
                         "e.g. pip install mujoco)") from None
    except (ValueError, OSError) as problem:  # an unknown name, or a script that fails (it is named)
        raise UsageError(str(problem)) from None
    try:
        return scenario.with_settings(settings)
    except ValueError as problem:
        raise UsageError(str(problem)) from None


def _setup(scenario):
    """Build the scenario once, before any output is opened: bad parameters exit with 2, a
    rig that cannot be calibrated, or whose physics fails while it is, with 1 (any other
    error is unexpected: the generic message, or the traceback with --debug)."""
    try:
        return scenario.setup()
    except ValueError as problem:
        raise UsageError(f"{scenario.name}: {problem}") from None
    except CalibrationError as problem:
        raise Failure(f"{scenario.name}: calibration failed: {problem}") from None
    except PhysicsError as problem:
        raise Failure(f"{scenario.name}: the physics failed while calibrating: {problem}") from None


def available_memory_bytes() -> int:
    """Memory the system can give this process now (Linux MemAvailable; else physical)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def _check_memory(flag: str, count: int, bytes_each: float) -> None:
    """Refuse a ``flag`` count whose arrays would not fit in half the available memory."""
    budget = available_memory_bytes() // 2
    if count * bytes_each > budget:
        limit = int(budget // bytes_each)
        raise UsageError(f"{flag} {count:,} needs about {_bytes(count * bytes_each)} of memory and "
                         f"{_bytes(2 * budget)} is available: use at most {limit:,} here")


def _bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024:
            return f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} PiB"


def _states(setup) -> int:
    """The count columns a trace keeps per step: every bundle's states (a joint has two)."""
    return int(setup.estimator.initial(1).counts.shape[1])


def cmd_list(args) -> int:
    from .catalog import load, names
    for name in names():
        try:
            description = load(name).description
        except ImportError as problem:
            description = f"(cannot be loaded here: {problem})"
        print(f"{name:24s} {description}")
    return 0


def cmd_params(args) -> int:
    scenario = _scenario(args.scenario, args.settings)
    p = scenario.parameters
    if args.json:                             # the file first: a closed stdout must not cost it
        described = p.describe()
        for name, value in p.items():
            described[name]["value"] = value
        _write_json(args.json, {"scenario": scenario.name, "parameters": described})
    print(f"{scenario.name}: {scenario.description}")
    rows = [("name", "value", "unit", "allowed", "help")]
    rows += [(spec.name, _value_text(p[spec.name]), spec.unit or "", spec.allowed(), spec.help) for spec in p.specs]
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    for row in rows:
        print("  " + "  ".join(cell.ljust(w) for cell, w in zip(row[:4], widths)) + "  " + row[4])
    return 0


def _value_text(value) -> str:
    return str(value).lower() if isinstance(value, bool) else f"{value:g}" if isinstance(value, float) else str(value)


def cmd_run(args) -> int:
    from .simulate import simulate, wear, wear_entries, wire_rating
    if args.spawn:
        from .viz.streams import display_problem
        problem = display_problem()
        if problem:
            raise UsageError(f"--spawn needs a display ({problem}); use --serve to watch in a browser, "
                             "or --rrd FILE to record")
    if args.serve:
        from .viz.streams import busy_port
        taken = busy_port()
        if taken:
            raise UsageError(f"--serve needs port {taken[0]} ({taken[1]}) on 127.0.0.1, which is in use; "
                             "stop what holds it, or record with --rrd FILE")
    scenario = _scenario(args.scenario, args.settings)
    setup = _setup(scenario)
    if args.steps:                           # the trace: counts, estimates and outputs per step
        _check_memory("--steps", args.steps, 8 * (16 + 8 * _states(setup)))
    if args.rrd or args.spawn or args.serve:
        from .viz.streams import record_run  # a failed run keeps its partial recording, ERROR entry last
        trace = record_run(scenario, seed=args.seed, run_index=args.run_index, path=args.rrd,
                           spawn=args.spawn, serve=args.serve, n_steps=args.steps, setup=setup)
    else:
        trace = simulate(scenario, seed=args.seed, runs=[args.run_index], n_steps=args.steps, setup=setup)
    settling, over, rms = int(trace.settling_step()[0]), float(trace.overshoot()[0]), float(trace.rms_error()[0])
    wear_json = wear_entries(wear(setup.plant, 1), lambda a: float(a[0]))
    rating = wire_rating(setup.plant) if wear_json["peak_stress_MPa"] is not None else None
    if args.json:                             # the files first: a closed stdout must not cost them
        _write_json(args.json, {"scenario": scenario.name, "seed": args.seed, "run": args.run_index,
                                "reference": "tracking" if trace.is_tracking else "constant",
                                "settling_step": settling, "overshoot": over, "rms_error": rms,
                                "step_settling_s": _step_settling_s(trace, setup),
                                "output_unit": trace.metadata["output_unit"],
                                "parameters": trace.metadata["parameters"],
                                "y": trace.true_output[:, 0].tolist(), "y_measured": trace.y[:, 0].tolist(),
                                "nis": None if trace.nis is None else trace.nis[:, 0].tolist(),
                                "nis_mean": None if trace.nis is None else _nan_mean(trace.nis[1:, 0]),
                                "dead_fraction_estimate": None if trace.dead_fraction is None
                                else float(trace.dead_fraction[-1, 0]),
                                **wear_json, "rated_stress_MPa": rating[1] if rating else None,
                                "y_ref": trace.y_ref.tolist(),
                                "metadata": trace.metadata})
    if args.plot:
        from .viz.figures import plot_trace
        _atomic(args.plot, lambda tmp: plot_trace(trace, tmp))
    print(f"{scenario.name}: seed {args.seed}, run {args.run_index}, {trace.n_steps} steps")
    print(f"  {trace.summary()}")
    if args.rrd:
        _print_viewing_advice(args.rrd)
    if rating and wear_json["peak_stress_MPa"] > rating[1]:
        _warn_over_rated_stress(f"the peak wire stress {wear_json['peak_stress_MPa']:.0f} MPa exceeds", *rating)
    return 0


def _step_settling_s(trace, setup) -> list | None:
    """After each level of a stepped reference, the seconds to settle in the output's band
    (null: not within the level); null for another reference or a plant without a period."""
    from .reference import Steps
    period = trace.metadata.get("control_period_s")
    if not isinstance(setup.reference, Steps) or period is None:
        return None
    return [None if k < 0 else float(k * period) for k in trace.step_settling_steps()[:, 0]]


def _warn_over_rated_stress(what: str, wire: str | None, rated_MPa: float | None) -> None:
    """One line on stderr, after the results: a wire stress past the wire's rating."""
    print(f"smamuscle: warning: {what} the {rated_MPa:.4g} MPa rated stress of {wire} (its recommended maximum "
          f"for long life), beyond which the model has no fatigue, plastic strain or stroke decay (docs/physics.md "
          f"§6); lower the load or the pre-strain, or spread the load over more units", file=sys.stderr)


def _print_viewing_advice(path: Path) -> None:
    from .viz.streams import viewing_advice
    print(f"  recording {path}; open it with:")
    for line in viewing_advice(path):
        print(f"    {line}")


def cmd_montecarlo(args) -> int:
    scenario = _scenario(args.scenario, args.settings)
    setup = _setup(scenario)
    _check_memory("--runs", args.runs, 64)    # per-run results (settling, overshoot, horizon)
    if args.steps:
        from .montecarlo import block_runs
        block = args.batch_size or block_runs(setup.plant)
        _check_memory("--steps", args.steps, 8 * min(args.runs, block))   # the batch's outputs
    result = _montecarlo_on_workers(scenario, setup, args)
    if args.json:                             # the files first: a closed stdout must not cost them
        _write_json(args.json, result.to_json())
    if args.plot:
        from .viz.figures import plot_histograms
        _atomic(args.plot, lambda tmp: plot_histograms({scenario.name: result}, tmp))
    if args.rrd:                              # written to a hidden partial file, renamed once whole
        from .viz.streams import record_montecarlo
        record_montecarlo(result, scenario, args.seed, args.rrd, example_runs=min(3, args.runs),
                          n_steps=args.steps, setup=setup)
    s = result.settling_statistics
    print(f"{scenario.name}: {args.runs} runs, seed {args.seed}, horizon {result.horizon_steps} steps, "
          f"{result.wall_time_s:.2f} s")
    if not result.tracking:                   # a reference that moves is judged by its RMS error
        print(f"  settling step: median {_fmt(s['median'], 'g')}, mean {_fmt(s['mean'])}, "
              f"p90 {_fmt(s['p90'], '.4g')}, p99 {_fmt(s['p99'], '.4g')}, max {_fmt(s['max'], 'd')}, "
              f"unsettled {s['unsettled']}")
        o = result.overshoot_statistics
        print(f"  overshoot before settling: mean {_percent(o['mean'])}, p90 {_percent(o['p90'])}, "
              f"max {_percent(o['max'])}")
    r, unit = result.rms_error_statistics, result.metadata.get("output_unit", "")
    if r is not None:
        print(f"  RMS error: mean {r['mean']:.4g} {unit}, p90 {r['p90']:.4g} {unit}, max {r['max']:.4g} {unit}")
    if (levels := result.level_settling_statistics) is not None:
        period = result.metadata.get("control_period_s")
        median, p90, most = (_steps_and_seconds(levels[k], period) for k in ("median", "p90", "max"))
        print(f"  each level settles: {levels['settled']} of {levels['steps']}, in steps: median {median}, "
              f"p90 {p90}, max {most}")
    w = result.wear_statistics
    if w["joule_energy_J"] is not None:
        span = "over the horizon" if result.tracking else "up to settling"
        print(f"  {span}: Joule energy mean {w['joule_energy_J']['mean']:.4g} J, heater on "
              f"{_percent(w['heater_on_fraction']['mean'])}, peak stress max {w['peak_stress_MPa']['max']:.4g} MPa")
    if args.rrd:
        _print_viewing_advice(args.rrd)
    if result.runs_over_rated_stress:
        _warn_over_rated_stress(f"in {result.runs_over_rated_stress} of {result.runs} runs the peak wire stress "
                                f"(up to {w['peak_stress_MPa']['max']:.0f} MPa) exceeds", result.wire_name,
                                result.rated_stress_MPa)
    return 0


def _steps_and_seconds(steps: float | None, period_s: float | None) -> str:
    """``13 (5.2 s)``: control steps, and seconds where the plant has a control period."""
    if steps is None:
        return "-"
    return f"{steps:g}" + ("" if period_s is None else f" ({steps * period_s:.3g} s)")


def cmd_calibrate(args) -> int:
    from .physics.calibrate import calibrate
    from .physics.rigs import rig, rig_parameters
    settings = list(args.settings)
    if args.control_period:
        settings.append(f"control_period_s={args.control_period!r}")
    try:
        parameters = rig_parameters(args.scene).with_settings(settings)
        the_rig = rig(args.scene, parameters)
    except ValueError as problem:
        raise UsageError(f"calibrate: {problem}") from None
    try:
        result = calibrate(the_rig)
    except ValueError as problem:                    # a setting the plant refuses (the step guard)
        raise UsageError(f"calibrate: {problem}") from None
    except (CalibrationError, PhysicsError) as problem:
        raise Failure(f"calibration failed: {problem}") from None
    if args.json:                             # the file first: a closed stdout must not cost it
        _write_json(args.json, {**result.as_dict(), "parameters": parameters.as_dict()})
    row = ", ".join(f"{f:.3f}" for f in result.force_row)
    print(f"scene {args.scene}, control period {result.control_period_s} s: "
          f"d_heating {result.delay_states_heating}, d_cooling {result.delay_states_cooling}, K {result.K}")
    print(f"  output row [{row}] (paper: {list(result.paper_force_row)}), "
          f"one contracted unit {result.unit_output:.4g} {result.output_unit} of {result.output}")
    return 0


def _wire(args):
    """The wire of ``--set wire=...``, read and validated (a bad one is a UsageError)."""
    from .params import Parameters
    from .physics.wire import WIRE_PARAMETER, load_wire
    command = args.command if args.command != "wire" else f"wire {args.wire_command}"
    try:
        return load_wire(Parameters((WIRE_PARAMETER,)).with_settings(args.settings).wire)
    except ValueError as problem:
        raise UsageError(f"{command}: {problem}") from None


def cmd_datasheet(args) -> int:
    from .physics.datasheet import checks, stroke_against_bias
    wire = _wire(args)
    try:
        rows, strokes = checks(wire), stroke_against_bias(wire)
    except ValueError as problem:            # a wire that cannot meet the datasheet's conditions
        raise Failure(f"datasheet: {wire.name}: {problem}") from None
    if args.json:                             # the file first: a closed stdout must not cost it
        _write_json(args.json, {"wire": wire.name, "rows": [row.to_json() for row in rows],
                                "stroke_against_bias": [{"bias_MPa": b, "stroke_percent": s} for b, s in strokes]})
    print("| check | model | datasheet | conditions |")
    print("|---|---|---|---|")
    for row in rows:
        sheet = "—" if row.datasheet is None else f"{row.datasheet:.3g} {row.unit}"
        print(f"| {row.id} | {row.model:.3g} {row.unit} | {sheet} | {row.conditions} |")
    print("\n| bias (MPa) | " + " | ".join(f"{bias:g}" for bias, _ in strokes) + " |")
    print("|---|" + "---|" * len(strokes))
    print("| stroke (%) | " + " | ".join(f"{stroke:.2f}" for _, stroke in strokes) + " |")
    return 0


def cmd_wire(args) -> int:
    return WIRE_COMMANDS[args.wire_command](args)


def cmd_wire_test(args) -> int:
    from .physics.datasheet import thermal_cycle_rows
    wire = _wire(args)
    if not args.from_C < args.to_C:
        raise UsageError(f"wire test: --from-C {args.from_C:g} must lie below --to-C {args.to_C:g}")
    try:
        rows = thermal_cycle_rows(wire, args.stress_MPa, args.from_C, args.to_C)
    except ValueError as problem:                   # a cycle that does not span the transformation
        raise UsageError(f"wire test: {problem}") from None
    if args.json:                             # the files first: a closed stdout must not cost them
        _write_json(args.json, {"wire": wire.document(), "rows": rows})
    if args.plot:
        from .viz.thermal_cycle import plot_thermal_cycles
        _atomic(args.plot, lambda tmp: plot_thermal_cycles(rows, wire.name, tmp))
    span = f"{args.from_C:g} → {args.to_C:g} → {args.from_C:g} °C"
    print(f"{wire.name}, constant load, {span} at {args.rate_K_per_min:g} K/min "
          f"({2 * (args.to_C - args.from_C) / args.rate_K_per_min:.0f} min a cycle):")
    print("| stress (MPa) | actuation strain (%) | heating 0.9 / 0.5 / 0.1 (°C) | cooling 0.1 / 0.5 / 0.9 (°C) "
          "| width (K) | tangent A_s / A_f / M_s / M_f (°C) |")
    print("|---|---|---|---|---|---|")
    for row in rows:
        heating, cooling, tangent = (" / ".join(_celsius(v) for v in row[k].values())
                                     for k in ("heating_C", "cooling_C", "tangent_C"))
        print(f"| {row['stress_MPa']:g} | {row['actuation_strain_percent']:.2f} | {heating} | {cooling} "
              f"| {_celsius(row['width_K'])} | {tangent} |")
    return 0


def _celsius(value: float) -> str:
    return f"{value:.1f}" if np.isfinite(value) else "n/a"


def cmd_wire_fit(args) -> int:
    from .physics.fit import FITTED_FIELDS, fit_wire, read_loop
    from .physics.wire import FILE_FIELDS
    base = _wire(args)
    try:
        loops = [read_loop(path) for path in args.files]
        result = fit_wire(loops, base, progress=True)
    except ValueError as problem:                   # bad data, or data the model cannot take
        raise UsageError(f"wire fit: {problem}") from None
    result.wire.write_toml(args.out)               # the file first: a closed stdout must not cost it
    print(f"{len(loops)} loops fitted, wire written to {args.out}:")
    print("| field | fitted | unit |")
    print("|---|---|---|")
    for name in FITTED_FIELDS:
        spec = FILE_FIELDS[name]
        print(f"| {spec.key} | {float(spec.from_si(getattr(result.wire, name))):.4g} | {spec.unit} |")
    print("\n| file | stress (MPa) | heating 0.9 / 0.5 / 0.1 (K) | cooling 0.1 / 0.5 / 0.9 (K) | stroke (% strain) "
          "| strain RMS (%) |")
    print("|---|---|---|---|---|---|")
    for r in result.residuals:
        heating, cooling = (" / ".join(_signed(v, 1) for v in d.values()) for d in (r.heating_K, r.cooling_K))
        print(f"| {r.path.name} | {r.stress_MPa:.4g} | {heating} | {cooling} | {_signed(r.stroke_percent, 2)} "
              f"| {r.strain_rms_percent:.2f} |")
    print("residuals: measured − fitted model; not fitted (the files' strain offsets are free): moduli, "
          "thermal expansion, detwinning start σ_s, thermal constants")
    for note in result.notes:
        print(f"note: {note}")
    return 0


def _signed(value: float, digits: int) -> str:
    return f"{round(value, digits) + 0.0:+.{digits}f}"              # + 0.0: no "-0.0"


WIRE_COMMANDS = {"test": cmd_wire_test, "fit": cmd_wire_fit}


def cmd_bench(args) -> int:
    from .bench import QUICK_ROWS, check_row_ids, estimate_line, machine, run_benchmarks
    if args.quick and args.rows:
        raise UsageError("--quick chooses its own rows; give either --quick or ROW_IDs")
    row_ids = list(QUICK_ROWS) if args.quick else args.rows
    try:
        check_row_ids(row_ids)
    except ValueError as problem:
        raise UsageError(str(problem)) from None
    print(estimate_line(row_ids, args.runs), file=sys.stderr, flush=True)
    rows, seconds = run_benchmarks(row_ids, runs=args.runs, progress=True)
    if args.json:
        _write_json(args.json, {"machine": machine(), "rows": [r.to_json() for r in rows], "wall_seconds": seconds})
    return 0


def cmd_campaign(args) -> int:
    from . import campaign as campaigns
    from . import campaign_executors as executors
    if args.verify and args.resume:
        raise UsageError("--verify checks a finished --out and --resume runs in it; give one of them")
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out {args.out} is a file; give a folder")
    if args.scheduler:
        _check_scheduler(args.scheduler)
    try:
        spec = campaigns.read(args.file, check_size=lambda size: _check_campaign_size(args, size))
        if args.verify:
            return _verify_campaign(spec, args.out)
        campaigns.check_folder(spec, args.out, args.resume)
        _check_out(args.out, campaigns.disk_bytes(spec, args.out))
        _check_chunk_memory(args, spec)
        executor = _executor(args, spec.n_chunks)
    except campaigns.CampaignError as problem:
        raise UsageError(str(problem)) from None
    try:                                      # the executor is stopped on every way out
        estimate = _campaign_estimate(args, spec, executor)
        print(f"{args.file}: {len(spec.cells)} cells × {spec.runs} runs, seed {spec.seed}, "
              f"{spec.n_chunks} chunks on {executor.name}; {estimate}", flush=True)
        campaigns.check(spec, progress=True)   # every cell (a bar on a terminal): still before --out is made
        summary = campaigns.run(spec, args.out, executor, resume=args.resume)
        executor.close()
        from .viz.figures import campaign_figures
        campaign_figures(spec, args.out, summary, campaigns.read_runs(args.out, spec))
    except campaigns.CampaignError as problem:
        raise UsageError(str(problem)) from None
    except KeyboardInterrupt:
        executor.close()
        print(f"smamuscle: interrupted; {_campaign_saved(args, spec)}", file=sys.stderr)
        return 130
    except (executors.WorkerLost, OSError, RuntimeError, ValueError) as problem:  # a crash keeps what is saved
        if args.debug:
            raise
        raise Failure(f"{type(problem).__name__}: {_one_line(problem)}; {_campaign_saved(args, spec)}") from None
    finally:
        executor.close()
    for cell in summary["cells"]:
        s = cell["settling_step"]
        shown = ", ".join(f"{k}={v}" for k, v in cell["parameters"].items() if k in spec.axes)
        shown = f" ({shown})" if shown else ""
        print(f"  cell {cell['cell']}{shown}: settling median {_fmt(s['median'], 'g')}, mean {_fmt(s['mean'])}, "
              f"p90 {_fmt(s['p90'], '.4g')}, unsettled {s['unsettled']}")
    print(f"  results in {args.out}: runs/ (Parquet), summary.json, summary.parquet, overview.png, figures/")
    _warn_campaign_over_rated_stress(spec, summary, campaigns)
    return 0


def _warn_campaign_over_rated_stress(spec, summary: dict, campaigns) -> None:
    """One line: the cells in which some run's peak wire stress exceeded its wire's rating."""
    over = []
    for cell, entry in zip(spec.cells, summary["cells"]):
        peak = entry["peak_stress_MPa"]["max"]
        rating = campaigns.wire_rating(cell) if peak is not None else None
        if rating and peak > rating[1]:
            over.append((cell.index, peak, *rating))
    if over:
        worst = max(over, key=lambda o: o[1])
        cells = ", ".join(str(o[0]) for o in over[:10]) + (", ..." if len(over) > 10 else "")
        _warn_over_rated_stress(f"in {len(over)} of {len(spec.cells)} cells ({cells}) the peak wire stress "
                                f"(up to {worst[1]:.0f} MPa, cell {worst[0]}) exceeds", *worst[2:])


#: memory, roughly: per run of the runs table (read whole for the summaries and figures),
#: per chunk (its task and manifest entry), per step of a run's reference in each process,
#: and per run of a chunk being run (its plant, estimator and policy state) and per unit of it
CAMPAIGN_BYTES = {"row": 256, "chunk": 4096, "step": 32, "run": 16 << 10, "unit": 64}
ASK_ABOVE_S = 3600                    # a longer campaign needs --yes when stdin is a terminal


def _check_campaign_size(args, size) -> None:
    """Refuse, before any cell is listed, a campaign whose tables would not fit in memory."""
    c, at = CAMPAIGN_BYTES, {key: f"{args.file}:{line}:" for key, line in size.lines.items()}
    _check_memory(f"{at['runs']} runs × cells =", size.runs * size.cells, c["row"])
    _check_memory(f"{at['chunk_runs']} chunks (cells × runs / chunk_runs)", size.chunks, c["chunk"])
    if size.steps:                     # each worker's reference, and the estimate's here
        processes = _local_workers(args, size.chunks) + 1
        _check_memory(f"{at['steps']} steps =", size.steps, c["step"] * processes)


def _check_chunk_memory(args, spec) -> None:
    """Refuse chunks that the local workers could not hold at once."""
    from .campaign import n_units
    key = "chunk_runs" if spec.chunk_runs <= spec.runs else "runs"
    per_run = CAMPAIGN_BYTES["run"] + CAMPAIGN_BYTES["unit"] * max(map(n_units, spec.cells))
    _check_memory(f"{args.file}:{spec.line(key)}: {key} =", min(spec.chunk_runs, spec.runs),
                  per_run * max(1, _local_workers(args, spec.n_chunks)))


def _check_out(out: Path, needed: int) -> None:
    """--out (or the folder it is made in) must be writable, with room for ``needed`` bytes."""
    import shutil
    folder = out if out.exists() else out.parent
    if not folder.is_dir():
        raise UsageError(f"--out {out}: folder {folder} does not exist; create it first")
    for path in (folder, out / "runs"):
        if path.exists() and not os.access(path, os.W_OK | os.X_OK):
            raise UsageError(f"--out {out}: {path} is not writable; choose another --out")
    free = shutil.disk_usage(folder).free
    if free < needed:
        raise UsageError(f"--out {out}: its disk has {_bytes(free)} free and the campaign needs about "
                         f"{_bytes(needed)}; free some space or choose another --out")


def _campaign_estimate(args, spec, executor) -> str:
    """The estimated wall time, in words; over an hour, on a terminal, it needs --yes."""
    from .campaign import estimate_seconds
    seconds = estimate_seconds(spec, executor.workers, args.out if args.resume else None)
    plural = "s" if executor.workers > 1 else ""
    text = f"estimated {_duration(seconds)} on {executor.workers} worker{plural}"
    if seconds > ASK_ABOVE_S and sys.stdin.isatty() and not args.yes:
        raise UsageError(f"{args.file}: {text}, over an hour; add --yes to start it")
    return text


def _duration(seconds: float) -> str:
    for unit, size, form in (("days", 86400, ".1f"), ("h", 3600, ".1f"), ("min", 60, ".0f")):
        if seconds >= 2 * size:
            return f"{seconds / size:{form}} {unit}"
    return f"{max(1, round(seconds))} s"


def _campaign_saved(args, spec) -> str:
    """How many chunks verify in --out and, when resuming can work, how to resume."""
    from . import campaign as campaigns
    saved = campaigns.chunks_saved(spec, args.out)
    text = f"{saved} of {spec.n_chunks} chunks are saved in {args.out}"
    problem = campaigns.resume_problem(spec, args.out)
    if problem is None:
        return f"{text}; resume with: smamuscle campaign {args.file} --out {args.out} --resume"
    return f"{text}, but --resume cannot work there ({problem})" if saved else f"no chunk is saved in {args.out}"


def _verify_campaign(spec, out: Path) -> int:
    """--verify: exit 0 with one line if ``out`` is whole, else 1 naming what is wrong."""
    from .campaign import verify
    verified, problems = verify(spec, out)
    line = f"{out}: {verified} of {spec.n_chunks} chunks verified"
    if problems:
        raise Failure(f"{line}; {'; '.join(problems)}")
    print(f"{line}; summary.json and summary.parquet match the runs; every figure is there")
    return 0


def _check_scheduler(address: str) -> None:
    """--scheduler must be an address Dask can dial: a scheme it knows, a host and a port."""
    try:
        from distributed.comm.addressing import parse_address, parse_host_port
        from distributed.comm.registry import get_backend
    except ImportError:
        from .campaign_executors import DASK_EXTRA
        raise UsageError(DASK_EXTRA) from None
    try:
        scheme, location = parse_address(address)
        get_backend(scheme)
        if scheme in ("tcp", "tls", "ws", "wss"):
            host, port = parse_host_port(location)
            if not host or any(c.isspace() for c in host) or not 0 < port < 65536:
                raise ValueError(f"host {host!r}, port {port}")
    except (ValueError, TypeError) as problem:
        raise UsageError(f"--scheduler {address!r} is not a Dask scheduler address ({_one_line(problem)}); "
                         "give tcp://HOST:PORT") from None


def _montecarlo_on_workers(scenario, setup, args):
    from .campaign import montecarlo_on_workers
    from .campaign_executors import WorkerLost
    try:
        return montecarlo_on_workers(scenario, args.runs, args.workers, args.batch_size, seed=args.seed,
                                     n_steps=args.steps, progress=True, setup=setup)
    except WorkerLost as problem:
        raise Failure(f"{scenario.name}: {problem}; run again, or with --workers 1") from None


def _local_workers(args, n_chunks: int) -> int:
    """Worker processes on this machine: local ones, a LocalCluster's, none for a --scheduler."""
    from .campaign_executors import cores
    if args.scheduler:
        return 0
    return args.dask_workers or min(args.workers or cores(), n_chunks)


def _executor(args, n_chunks: int):
    from . import campaign_executors as executors
    if args.dask_workers or args.scheduler:
        what = f"reach the Dask scheduler {args.scheduler}" if args.scheduler else "start a Dask LocalCluster"
        try:
            return executors.Dask(args.dask_workers, args.scheduler)
        except ImportError as problem:
            raise UsageError(str(problem)) from None
        except (OSError, ValueError, TypeError) as problem:         # TimeoutError is an OSError
            raise UsageError(f"cannot {what}: {_one_line(problem)}") from None
    workers = _local_workers(args, n_chunks)
    return executors.InProcess() if workers <= 1 else executors.Processes(workers)


COMMANDS = {"list": cmd_list, "params": cmd_params, "run": cmd_run, "montecarlo": cmd_montecarlo,
            "calibrate": cmd_calibrate, "campaign": cmd_campaign, "datasheet": cmd_datasheet, "bench": cmd_bench,
            "wire": cmd_wire}


def _fmt(value, spec=".3f"):
    return "n/a" if value is None else format(value, spec)


def _nan_mean(values) -> float | None:
    """The mean of the finite values (None if there are none)."""
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else None


def _percent(fraction) -> str:
    return "n/a" if fraction is None else f"{100 * fraction:.1f} %"


def _write_json(path: Path, payload: dict) -> None:
    """Write the results; if that fails after the computation, keep them in a named
    temporary file and say where (exit 1)."""
    from .files import write_json
    try:
        write_json(path, payload)
    except OSError as problem:
        from .files import strict
        fd, kept = tempfile.mkstemp(prefix=f"smamuscle-{path.stem[:32]}-", suffix=path.suffix)
        with os.fdopen(fd, "w") as f:                # straight into the file mkstemp made
            json.dump(strict(payload), f, indent=1, allow_nan=False)
        raise Failure(f"could not write {path} ({problem.strerror or problem}); the results are kept in {kept}") \
            from None


def _atomic(path: Path, write) -> None:
    from .files import replace_atomically
    replace_atomically(path, write)


if __name__ == "__main__":
    sys.exit(main())
