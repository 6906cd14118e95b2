"""Campaigns: parameter sweeps from a TOML file, run in chunks that survive interruption.

A campaign file names a scenario (a registered name or a scenario script), ``runs`` per
cell, a root ``seed``, an optional horizon ``steps`` and the cells: fixed parameters in
``[set]``, a ``[grid]`` (every combination of its lists is a cell; ``scenario`` may be
an axis) and/or explicit ``[[cells]]`` tables (each combined with every grid combination,
for values that go together, such as n_units and a reachable y_ref; a table's ``label``
names its series in the overview figure and is a column of the results). Every cell uses the campaign's seed, so
run k of a cell is ``smamuscle run SCENARIO --set ... --seed SEED --run-index k`` in
every cell (common random numbers, which pair the comparisons between cells).

:func:`read` parses the file (its sizes are known, and can be refused, before any cell is
listed); :func:`check` builds each distinct cell's setup once, so a bad value is a
:class:`CampaignError` naming its line before anything runs; :func:`read_checked` does both.

The runs of a cell are split into chunks of ``chunk_runs``; each chunk is one task for an
executor (:mod:`smamuscle.campaign_executors`) and, once done, one Parquet file in ``DIR/runs/``
written atomically, whose schema metadata holds its identity (the campaign file's SHA-256,
the seed, the cell and the runs). ``DIR/campaign.json`` is the campaign and a manifest of
the saved chunks (cell, runs, rows, SHA-256 of the file), rewritten atomically after the
chunks (at most once a second, and on every way out). ``--resume`` verifies every chunk
(the manifest's SHA-256 and the columns, or, for a chunk written just before a crash and
not yet listed, its identity, columns and rows), runs the missing, damaged or foreign ones
(a chunk an older version wrote with other columns is one), and the results equal an
uninterrupted run's. Per run: ``settling_step`` (−1 if unsettled), ``overshoot``
(before settling, as a fraction of y_ref), ``rms_error`` and ``steps`` (over the steps
simulated: up to settling + 2 for a constant reference, the whole horizon for a tracking
one), ``nis_mean``, a physics plant's energy and wear over the same steps
(:data:`~smamuscle.plant.WEAR`, NaN for a plant without physics), plus one column per axis.
"""
from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import itertools
import json
import math
import os
import re
import sys
import time
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from . import catalog, metrics
from .errors import ConfigError
from .files import replace_atomically, strict, write_json
from .params import ParameterError
from .plant import WEAR

if TYPE_CHECKING:
    import pyarrow as pa

    from .montecarlo import MonteCarloResult, RunBlocks
    from .scenario import Scenario

KEYS = ("scenario", "runs", "seed", "steps", "chunk_runs", "set", "grid", "cells")
DEFAULT_CHUNK_RUNS = 100
#: the columns of every run, beside the axes, and their types
RUN_TYPES = {"cell": np.int32, "run": np.int64, "settling_step": np.int32, "overshoot": np.float64,
             "rms_error": np.float64, "steps": np.int32, "nis_mean": np.float64,
             **{k: np.float64 for k in WEAR}}
#: the per-run columns summarised for every cell in summary.json, beside the settling step
SUMMARISED = ("overshoot", "rms_error", *WEAR)


class CampaignError(ConfigError):
    """A campaign file that cannot run (CLI exit code 2); the message names file and line."""


@dataclass(frozen=True)
class Cell:
    """One combination: its scenario and the parameter values the campaign sets."""

    index: int
    scenario: str
    values: tuple[tuple[str, object], ...]
    line: int
    label: str = ""                   # a [[cells]] table's ``label``: its series in the overview

    @property
    def parameters(self) -> dict:
        """The cell's settings, the scenario first (what ``summary.json`` reports)."""
        return {"scenario": self.scenario, **dict(self.values)}


@dataclass(frozen=True)
class Chunk:
    """Runs ``first`` .. ``first + count − 1`` of one cell: one task, one Parquet file."""

    cell: Cell
    first: int
    count: int

    @property
    def name(self) -> str:
        return f"cell-{self.cell.index:04d}-runs-{self.first:08d}.parquet"


@dataclass(frozen=True)
class Campaign:
    """A campaign file: its cells and how their runs are chunked."""

    path: Path
    sha256: str
    runs: int
    seed: int
    steps: int | None
    chunk_runs: int
    axes: tuple[str, ...]             # what varies between cells (a column each), "label" included
    grid_axes: tuple[str, ...]        # the [grid]'s
    cells: tuple[Cell, ...]
    fixed: tuple[tuple[str, object], ...]
    axis_types: tuple[tuple[str, str], ...]        # axis -> "int", "float", "bool" or "str"
    tables: int = 0                                # [[cells]] tables
    where: _Locator | None = field(default=None, compare=False, repr=False)   # set by read()

    def chunks(self) -> list[Chunk]:
        return [Chunk(cell, first, min(self.chunk_runs, self.runs - first))
                for cell in self.cells for first in range(0, self.runs, self.chunk_runs)]

    @property
    def n_chunks(self) -> int:
        return len(self.cells) * math.ceil(self.runs / self.chunk_runs)

    def describe(self) -> dict:
        """The ``campaign`` entry of ``summary.json``."""
        return {"file": self.path.name, "sha256": self.sha256, "runs": self.runs, "seed": self.seed,
                "steps": self.steps, "chunk_runs": self.chunk_runs, "axes": list(self.axes), "set": dict(self.fixed),
                "cells": len(self.cells)}

    @property
    def locator(self) -> _Locator:
        """Where the keys are in the file (a campaign is made by :func:`read`, which sets it)."""
        if self.where is None:
            raise ValueError("this Campaign was not read from a file; use smamuscle.campaign.read(path)")
        return self.where

    def line(self, key: str) -> int:
        """The line of a top-level key in the file (1 if it is not there)."""
        return self.locator.line_of(key, "") or 1

    def table_of(self, cell: Cell) -> str:
        """The table that defines the cell's values: its [[cells]] table, or the [grid]."""
        return f"cells[{cell.index // max(1, len(self.cells) // self.tables)}]" if self.tables else "grid"


class Size(NamedTuple):
    """A campaign's numbers, known before any cell is listed (the CLI checks them against memory)."""

    cells: int
    runs: int
    chunk_runs: int
    steps: int | None
    lines: dict                       # "runs", "steps", "chunk_runs" -> line in the file

    @property
    def chunks(self) -> int:
        return self.cells * math.ceil(self.runs / self.chunk_runs)


# --- reading and checking the file ---------------------------------------------------------

def read_checked(path, check_size=None, progress: bool = False) -> Campaign:
    """Read a campaign file and check every cell (:func:`read`, then :func:`check`)."""
    campaign = read(path, check_size)
    check(campaign, progress=progress)
    return campaign


def read(path, check_size=None) -> Campaign:
    """Parse a campaign file and load its scenarios; a malformed file or an unknown scenario
    is a :class:`CampaignError`. ``check_size(Size)`` is called before any cell is listed."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as problem:
        raise CampaignError(f"cannot read the campaign file {path}: {problem.strerror or problem}") from None
    try:
        text = raw.decode("utf-8")
        spec = tomllib.loads(text)
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as problem:
        at = re.search(r"\(at line (\d+), column \d+\)", str(problem))
        raise CampaignError(f"{path}:{at.group(1) if at else 1}: not a valid TOML file: {problem}") from None
    where = _Locator(path, text)
    unknown = [k for k in spec if k not in KEYS]
    if unknown:
        raise where.error(unknown[0], "", f"unknown key {unknown[0]!r}; a campaign has {', '.join(KEYS)}")
    runs = _integer(spec, "runs", where, minimum=1, required=True)
    seed = _integer(spec, "seed", where, minimum=0, default=0)
    steps = _integer(spec, "steps", where, minimum=1, default=None)
    chunk_runs = _integer(spec, "chunk_runs", where, minimum=1, default=DEFAULT_CHUNK_RUNS)
    fixed = _table(spec, "set", where)
    grid, listed = _table(spec, "grid", where), spec.get("cells")
    if listed is not None and (not isinstance(listed, list) or not all(isinstance(c, dict) for c in listed)
                               or not listed):
        raise where.error("cells", "", "cells must be one or more [[cells]] tables")
    for name, values in grid.items():
        if not isinstance(values, list) or not values:
            raise where.error(name, "grid", f"grid axis {name} must be a non-empty list of values")
    scenario = spec.get("scenario")
    if scenario is not None and not isinstance(scenario, str):
        raise where.error("scenario", "", "scenario must be a scenario name or the path of a script, "
                          "in quotes (list several under [grid])")
    if check_size is not None:
        n_cells = len(listed or [None]) * math.prod(len(v) for v in grid.values())
        check_size(Size(n_cells, runs, chunk_runs, steps,
                        {k: where.line_of(k, "") or 1 for k in ("runs", "steps", "chunk_runs")}))
    axes = tuple(dict.fromkeys(k for table in listed or [{}] for k in [*table, *grid]))
    cells, references = [], {}
    for index, (combo, line) in enumerate(_combinations(grid, listed, fixed, where)):
        name = combo.get("scenario", scenario)
        if name is None:
            raise where.error("scenario", "", "no scenario: set scenario = NAME (or list it under [grid])")
        if not isinstance(name, str):
            raise CampaignError(f"{path}:{line}: scenario {name!r} must be a scenario name or a script path, "
                                "in quotes")
        label = combo.get("label", "")
        if not isinstance(label, str):
            raise where.error("label", "", "a cell's label must be a string, e.g. label = \"1 % noise\"", line=line)
        values = {**fixed, **{k: v for k, v in combo.items() if k not in ("scenario", "label")}}
        if name not in references:
            references[name] = _scenario_reference(name, path)
        cells.append(Cell(index, references[name], tuple(values.items()), line, label))
    campaign = Campaign(path, hashlib.sha256(raw).hexdigest(), runs, seed, steps, chunk_runs, axes, tuple(grid),
                        tuple(cells), tuple(fixed.items()), (), len(listed or ()), where)
    first: dict = {}
    for cell in cells:
        first.setdefault(cell.scenario, cell)
    for cell in first.values():               # each scenario loads once; a bad one names its line
        _load_scenario(campaign, cell)
    return dataclasses.replace(campaign, axis_types=tuple((a, _axis_type(first, a)) for a in axes))


def check(campaign: Campaign, cells=None, progress: bool = False) -> None:
    """Build the setup of every cell (or of ``cells``), once per distinct scenario and
    values; a bad value is a :class:`CampaignError` naming its line. ``progress`` shows a
    bar on a terminal (a grid of many physics cells takes a while)."""
    from .progress import ProgressBar
    cells = campaign.cells if cells is None else cells
    built = set()
    with ProgressBar(len(cells), "cells", progress, description="checking") as bar:
        for done, cell in enumerate(cells, start=1):
            if (cell.scenario, cell.values) not in built:
                built.add((cell.scenario, cell.values))
                try:
                    build(cell)
                except ValueError as problem:
                    raise _cell_error(campaign, cell, problem) from None
            bar.set_done(done)


def _cell_error(campaign: Campaign, cell: Cell, problem: Exception) -> CampaignError:
    """The error of a cell whose setup failed: at the line of its bad value, if one is, else its own."""
    where, table = campaign.locator, campaign.table_of(cell)
    for name, value in cell.values:
        try:
            _scenario(cell.scenario).with_parameters(**{name: value})
        except ParameterError as bad:
            return where.error(name, table if where.line_of(name, table) else "set", str(bad))
    shown = ", ".join(f"{k}={v}" for k, v in cell.parameters.items())
    return CampaignError(f"{where.path}:{cell.line}: cell {cell.index} ({shown}): {problem}")


def _load_scenario(campaign: Campaign, cell: Cell) -> None:
    where, table = campaign.locator, campaign.table_of(cell)
    try:
        _scenario(cell.scenario)
    except Exception as problem:  # a script that fails to load
        line = where.line_of("scenario", table) or where.line_of("scenario", "grid") or where.line_of("scenario", "")
        raise CampaignError(f"{where.path}:{line or 1}: scenario {cell.scenario!r}: {problem}") from None


@functools.lru_cache(maxsize=64)
def _scenario(reference: str):
    """A cell's scenario, loaded once per process (a script runs once, not once per cell)."""
    return catalog.load(reference)


def _axis_type(scenarios, axis: str) -> str:
    """The type of an axis's column: its parameter's, or text if the scenarios disagree."""
    if axis in ("scenario", "label"):
        return "str"
    types = set()
    for scenario in scenarios:
        with contextlib.suppress(ParameterError):       # an unknown one: check() names its line
            types.add(_scenario(scenario).parameters.spec(axis).type.__name__)
    return types.pop() if len(types) == 1 else "str"


def _combinations(grid: dict, listed, fixed: dict, where):
    """Each cell's varying values and the line that defines it: every [[cells]] table (or
    none) combined with every combination of the [grid] (generated: a large grid is not
    held twice)."""
    tables = [({}, where.table_line("grid"))] if listed is None else [
        (dict(c), where.table_line(f"cells[{k}]")) for k, c in enumerate(listed)]
    for table, line in tables:
        twice = sorted(set(table) & set(grid))
        if twice:
            raise where.error(twice[0], "grid", f"{twice[0]} is both a [grid] axis and set in [[cells]]; keep one")
        twice = sorted(set(fixed) & {*table, *grid})
        if twice:
            raise where.error(twice[0], "set", f"{twice[0]} is set in [set] and varied too; keep one")
        for values in itertools.product(*grid.values()):
            yield {**table, **dict(zip(grid, values))}, line


def _scenario_reference(name: str, campaign_path: Path) -> str:
    """A registered name as is; a script path relative to the campaign file, made absolute."""
    if name in catalog.CATALOG or not name.endswith(".py"):
        return name
    script = Path(name)
    return str(script if script.is_absolute() else (campaign_path.parent / script).resolve())


@functools.lru_cache(maxsize=8)
def build(cell: Cell, n_threads: int | None = None):
    """The cell's scenario and setup, built once per process (a worker compiles its own
    MuJoCo model from the scene and parameters)."""
    scenario = _scenario(cell.scenario).with_parameters(**dict(cell.values))
    if n_threads is not None and "n_threads" in scenario.parameters:
        run_as = scenario.with_parameters(n_threads=n_threads)
    else:
        run_as = scenario
    return scenario, run_as.setup()


def wire_rating(cell: Cell) -> tuple[str, float] | None:
    """``(name, rated stress in MPa)`` of the wire a physics cell sets up (its ``wire``
    parameter, as every sma-* scenario has), without building it; None for a cell without."""
    parameters = _scenario(cell.scenario).with_parameters(**dict(cell.values)).parameters
    if "wire" not in parameters:
        return None
    from .physics.wire import load_wire
    wire = load_wire(parameters.wire)
    return wire.name, float(wire.rated_stress_Pa) * 1e-6


def n_units(cell: Cell) -> int:
    """The cell's bundle size, as far as it is known before the cell is checked (1 for a
    scenario without one)."""
    value = dict(cell.values).get("n_units")
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    return _scenario(cell.scenario).parameters.get("n_units", 1)


def _integer(spec, key, where, minimum, required=False, default=None):
    if key not in spec:
        if required:
            raise where.error(key, "", f"missing {key} = N (an integer >= {minimum})", line=1)
        return default
    value = spec[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise where.error(key, "", f"{key} = {value!r} is not allowed: it must be an integer >= {minimum}")
    return value


def _table(spec, key, where) -> dict:
    value = spec.get(key, {})
    if not isinstance(value, dict):
        raise where.error(key, "", f"{key} must be a table ([{key}])")
    return value


class _Locator:
    """Lines of keys in the campaign text (tomllib gives values, not where they were)."""

    HEADER = re.compile(r"^\s*(\[\[?)\s*([\w.\-\"]+)\s*\]\]?")

    def __init__(self, path: Path, text: str):
        self.path, self.lines = path, text.splitlines()

    def _tables(self):
        table, counts = "", {}
        for number, line in enumerate(self.lines, start=1):
            header = self.HEADER.match(line)
            if header:
                name = header.group(2).strip('"')
                if header.group(1) == "[[":
                    counts[name] = counts.get(name, -1) + 1
                    name = f"{name}[{counts[name]}]"
                table = name
                yield number, table, None
            else:
                yield number, table, line

    def line_of(self, key: str, table: str) -> int | None:
        pattern = re.compile(rf"^\s*[\"']?{re.escape(key)}[\"']?\s*=")
        for number, current, line in self._tables():
            if current == table and line is not None and pattern.match(line):
                return number
        return None

    @functools.cached_property
    def _headers(self) -> dict:
        """Each table's header line (found once: a file may hold thousands of [[cells]])."""
        headers: dict = {}
        for number, table, line in self._tables():
            if line is None:
                headers.setdefault(table, number)
        return headers

    def table_line(self, table: str) -> int:
        return self._headers.get(table, 1)

    def error(self, key: str, table: str, message: str, line: int | None = None) -> CampaignError:
        line = line or self.line_of(key, table) or (self.table_line(table) if table else 1)
        return CampaignError(f"{self.path}:{line}: {message}")


# --- how long and how large ----------------------------------------------------------------

ESTIMATE_BUDGET_S = 0.5               # each sampled cell is timed for at most this long
ESTIMATE_RUNS = 16                    # runs in the timed batch (at most a chunk)
FIGURE_S = 0.5                        # a cell's histogram and summary (0.45 s measured)
#: bytes on disk, roughly: per run (Parquet, ~22 measured), per chunk file, per cell (its
#: figure, ~25 KB, and summary entries) and once (overview, campaign files, temporaries)
DISK_BYTES = {"run": 32, "chunk": 8 << 10, "cell": 64 << 10, "fixed": 1 << 20}


class _Enough(Exception):
    """The timing budget is spent."""


class _Clock:
    """An observer of the loop that counts the run-steps done and stops it after ``budget_s``."""

    def __init__(self, budget_s: float):
        self.started, self.budget_s = time.perf_counter(), budget_s
        self.run_steps, self.steps, self.active, self.stopped = 0, 0, 0, False

    def __call__(self, step) -> None:
        self.run_steps += step.active.size
        self.steps, self.active = step.t + 1, step.active.size
        if time.perf_counter() - self.started > self.budget_s:
            self.stopped = True
            raise _Enough

    def seconds_per_run(self, runs: int, horizon: int) -> float:
        """Seconds per run; a run still going when the budget ran out is counted for as many
        steps again as it has run (at most to the horizon)."""
        left = self.active * min(self.steps, horizon - self.steps) if self.stopped else 0
        return (time.perf_counter() - self.started) / max(1, self.run_steps) * (self.run_steps + left) / runs


def estimate_seconds(campaign: Campaign, workers: int, out: Path | None = None) -> float:
    """A rough wall time for the campaign (its chunks not yet in ``out``, if given) on
    ``workers``: a batch of the first and last cells' runs is timed (checking them first),
    times the runs, plus checking every cell and drawing its figure."""
    sample = list(dict.fromkeys((campaign.cells[0], campaign.cells[-1])))
    started = time.perf_counter()
    check(campaign, sample)
    check_s = (time.perf_counter() - started) / len(sample)
    per_run = sum(_seconds_per_run(campaign, cell) for cell in sample) / len(sample)
    runs = campaign.runs * len(campaign.cells) if out is None else sum(
        c.count for c in campaign.chunks() if not (out / "runs" / c.name).exists())
    return per_run * runs / max(1, workers) + (check_s + FIGURE_S) * len(campaign.cells)


def _seconds_per_run(campaign: Campaign, cell: Cell) -> float:
    from .montecarlo import run_batch
    _, setup = build(cell)
    horizon = campaign.steps or setup.horizon
    y_ref = setup.reference_values(horizon)
    runs = np.arange(min(campaign.chunk_runs, campaign.runs, ESTIMATE_RUNS))
    clock = _Clock(ESTIMATE_BUDGET_S)
    with contextlib.suppress(_Enough):
        run_batch(setup, y_ref, campaign.seed, runs, retire=not metrics.is_tracking(y_ref), observers=(clock,))
    return clock.seconds_per_run(len(runs), horizon)


def disk_bytes(campaign: Campaign, out: Path) -> int:
    """A rough bound of what the campaign still writes in ``out`` (less the chunks there)."""
    runs = out / "runs"
    used = sum(p.stat().st_size for p in runs.glob("cell-*.parquet")) if runs.is_dir() else 0
    rest = len(campaign.cells) * DISK_BYTES["cell"] + DISK_BYTES["fixed"]
    chunks = campaign.runs * len(campaign.cells) * DISK_BYTES["run"] + campaign.n_chunks * DISK_BYTES["chunk"]
    return rest + max(0, chunks - used)


# --- running one chunk ---------------------------------------------------------------------

def run_chunk(chunk: Chunk, n_threads: int | None, seed: int, steps: int | None) -> dict:
    """The per-run results of ``chunk`` (plain arrays; pure: no file is touched): its run
    indices under ``"run"`` and :func:`~smamuscle.montecarlo.run_batch`'s, of which the
    campaign keeps the columns of :data:`RUN_TYPES`; ``n_threads`` is the executor's, for a physics
    plant (results do not depend on it)."""
    from .montecarlo import run_batch
    _, setup = build(chunk.cell, n_threads)
    y_ref = setup.reference_values(steps or setup.horizon)
    runs = np.arange(chunk.first, chunk.first + chunk.count)
    return {"run": runs, **run_batch(setup, y_ref, seed, runs, retire=not metrics.is_tracking(y_ref))}


#: a worker process's fewest runs in a Monte Carlo: fewer are not worth its start (about 0.7 s)
MIN_RUNS_PER_WORKER = 64


def montecarlo_workers(scenario: Scenario, n_runs: int, cores: int) -> int:
    """The worker processes ``smamuscle montecarlo`` uses by default: one per core for a
    physics scenario (one with a ``wire``: in NumPy its wire model holds the GIL, so its
    threads hardly overlap; compiled, processes and threads are alike), at least
    :data:`MIN_RUNS_PER_WORKER` runs each; one (this process) for the paper's plants, which
    a process would take longer to start than to run; one for a scenario without a
    :attr:`~smamuscle.scenario.Scenario.source` to build it from."""
    if "wire" not in scenario.parameters or scenario.source is None:
        return 1
    return max(1, min(cores, n_runs // MIN_RUNS_PER_WORKER))


def montecarlo_on_workers(scenario: Scenario, n_runs: int, workers: int | None = None,
                          batch_size: int | None = None, **options) -> MonteCarloResult:
    """:func:`~smamuscle.montecarlo.montecarlo` (``options`` are its own) on ``workers``
    processes, by default :func:`montecarlo_workers`'s, each with blocks of at most
    ``batch_size`` runs (default :func:`~smamuscle.montecarlo.block_runs` of its threads,
    and about ``n_runs / workers``) on cores / workers threads (whatever ``n_threads``); in
    this process for one. The workers are spawned: a script that calls this needs
    ``if __name__ == "__main__":`` around it."""
    from . import campaign_executors as executors
    from .montecarlo import block_runs, montecarlo
    workers = min(workers or montecarlo_workers(scenario, n_runs, executors.cores()), n_runs)
    if workers <= 1:
        return montecarlo(scenario, n_runs, batch_size=batch_size, **options)
    if batch_size is None:
        if options.get("setup") is None:
            options["setup"] = scenario.setup()
        batch_size = block_runs(options["setup"].plant, max(1, executors.cores() // workers))
    pool = executors.Processes(workers)
    try:
        return montecarlo(scenario, n_runs, batch_size=min(batch_size, -(-n_runs // workers)),
                          run_blocks=montecarlo_blocks(pool), **options)
    finally:
        pool.close()


def montecarlo_blocks(executor) -> RunBlocks:
    """A :class:`~smamuscle.montecarlo.RunBlocks` on ``executor``: each block of runs is a
    chunk of a one-cell campaign (:func:`run_chunk`) whose worker builds the scenario again
    from its ``source`` and parameters, so every run is the run it is in this process."""
    def run_blocks(scenario: Scenario, seed: int, n_steps: int, blocks: list[np.ndarray]) -> Iterator[dict]:
        if scenario.source is None:
            raise ValueError(f"{scenario.name}: worker processes build a scenario from its name or script "
                             "(smamuscle.catalog.load); this one was composed or given another build in "
                             "Python: run it in this process")
        cell = Cell(0, scenario.source, tuple(scenario.parameters.as_dict().items()), 0)
        task = functools.partial(run_chunk, seed=seed, steps=n_steps)
        for _, result in executor.results(task, [Chunk(cell, int(b[0]), len(b)) for b in blocks]):
            yield result
    return run_blocks


def _arrow():
    """pyarrow and its Parquet module, imported where a campaign's files are written or
    read: a Monte Carlo worker, which imports this module for :func:`run_chunk`, never
    needs them (0.2 s of its start)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    return pa, pq


def _arrow_type(kind: str):
    """The Arrow type of an axis of ``kind`` (int, float, bool or str)."""
    pa, _ = _arrow()
    return {"int": pa.int64(), "float": pa.float64(), "bool": pa.bool_(), "str": pa.string()}[kind]


#: the key of a chunk's identity in its Parquet schema metadata
IDENTITY = b"smamuscle.campaign"


def chunk_schema(campaign: Campaign) -> pa.Schema:
    """The columns of every chunk: the run columns, then one per axis (typed by its parameter)."""
    pa, _ = _arrow()
    return pa.schema([(k, pa.from_numpy_dtype(t)) for k, t in RUN_TYPES.items()]
                     + [(axis, _arrow_type(kind)) for axis, kind in campaign.axis_types])


def chunk_identity(campaign: Campaign, chunk: Chunk) -> dict:
    """What a chunk file says it is (its schema metadata): whose campaign, which runs."""
    return {"campaign_sha256": campaign.sha256, "seed": campaign.seed, "cell": chunk.cell.index,
            "first_run": chunk.first, "runs": chunk.count}


def chunk_table(campaign: Campaign, chunk: Chunk, result: dict) -> pa.Table:
    """One chunk's rows, with its identity in the schema metadata."""
    pa, _ = _arrow()
    n = chunk.count
    values = {"cell": np.full(n, chunk.cell.index), **result}
    columns = [pa.array(np.asarray(values[k]).astype(t)) for k, t in RUN_TYPES.items()]
    for axis, kind in campaign.axis_types:
        value = axis_value(chunk.cell, axis)
        columns.append(pa.array([str(value) if kind == "str" else value] * n, type=_arrow_type(kind)))
    schema = chunk_schema(campaign).with_metadata({IDENTITY: json.dumps(chunk_identity(campaign, chunk))})
    return pa.Table.from_arrays(columns, schema=schema)


def axis_value(cell: Cell, axis: str):
    """The cell's value of an axis: its scenario, or the (typed) parameter value."""
    if axis in ("scenario", "label"):
        return getattr(cell, axis)
    return _scenario(cell.scenario).parameters.with_values(**dict(cell.values))[axis]


def write_chunk(directory: Path, table: pa.Table, chunk: Chunk) -> dict:
    """``DIR/runs/<chunk>.parquet``, atomically (a reader never sees half a chunk); returns
    its manifest entry."""
    pa, pq = _arrow()
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    data = sink.getvalue().to_pybytes()
    replace_atomically(directory / chunk.name, lambda tmp: Path(tmp).write_bytes(data))
    return _entry(chunk, hashlib.sha256(data).hexdigest())


def _entry(chunk: Chunk, sha256: str) -> dict:
    return {"cell": chunk.cell.index, "first_run": chunk.first, "runs": chunk.count, "rows": chunk.count,
            "sha256": sha256}


# --- the output folder ---------------------------------------------------------------------

STATE_FILE = "campaign.json"
COPY_FILE = "campaign.toml"
#: what replace_atomically leaves when its process dies mid-write (".NAME.PID.RANDOM.SUFFIX"),
#: removed by the next write of NAME
TEMPORARY = re.compile(r"^\..+\.\d+\.\w+\.\w+$")


class Manifest:
    """``campaign.json``: the campaign (:meth:`Campaign.describe`) and every saved chunk's
    entry, rewritten atomically at most once a second as chunks arrive (:meth:`save` at the
    end: a chunk not yet listed is verified by its content on resume)."""

    def __init__(self, campaign: Campaign, out: Path, chunks: dict | None = None):
        self.campaign, self.path, self.chunks, self.saved_at = campaign, out / STATE_FILE, dict(chunks or {}), 0.0

    def add(self, name: str, entry: dict) -> None:
        self.chunks[name] = entry
        if time.monotonic() - self.saved_at >= 1.0:
            self.save()

    def save(self) -> None:
        write_json(self.path, {**self.campaign.describe(), "chunks": self.chunks})
        self.saved_at = time.monotonic()


def check_folder(campaign: Campaign, out: Path, resume: bool) -> None:
    """Refuse, before anything is written, an ``out`` that a fresh start or ``resume``
    cannot use (a :class:`CampaignError`)."""
    if resume:
        _open(campaign, out, "--resume")
    elif out.exists() and not _is_stub(out):
        raise CampaignError(f"{out} already exists and is not empty; add --resume to finish the campaign in it, "
                            "or choose another --out")


def prepare(campaign: Campaign, out: Path, resume: bool) -> tuple[Manifest, list[Chunk]]:
    """Create ``out``, or reopen it with ``resume`` (every chunk there is verified; the
    damaged or foreign ones are named on stderr and run again); returns the manifest and
    the chunks to run."""
    if not resume:
        check_folder(campaign, out, resume)
        return _start(campaign, out), campaign.chunks()
    entries, problems = _open(campaign, out, "--resume")
    if problems:
        _note(f"{out}: {'; '.join(problems)}; rebuilt from {campaign.path} and the chunks' own identity")
    if _file_sha256(out / COPY_FILE) != campaign.sha256:
        _copy_campaign_file(campaign, out)
    (out / "runs").mkdir(exist_ok=True)
    sound, faults = verify_chunks(campaign, out, entries)
    if faults:
        _note(f"re-running {len(faults)} damaged or foreign chunk{'s' if len(faults) > 1 else ''}: "
              + _listed([f"{name} ({why})" for name, why in faults.items()]))
    manifest = Manifest(campaign, out, sound)
    manifest.save()
    return manifest, [c for c in campaign.chunks() if c.name not in sound]


def _start(campaign: Campaign, out: Path) -> Manifest:
    """A new folder (or the stub an earlier failed start left, cleared); on failure, what
    was made is removed again, so nothing blocks the next start."""
    existed = out.exists()
    try:
        _clear_stub(out)
        (out / "runs").mkdir(parents=True, exist_ok=True)
        _copy_campaign_file(campaign, out)
        manifest = Manifest(campaign, out)
        manifest.save()
    except BaseException:
        _clear_stub(out)
        for folder in () if existed else (out / "runs", out):
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise
    return manifest


def _is_stub(out: Path) -> bool:
    """Whether ``out`` holds only what a start leaves before its first chunk (its campaign
    files, an empty runs/, temporaries)."""
    if not out.is_dir():
        return False
    names = {p.name for p in out.iterdir() if not TEMPORARY.match(p.name)}
    runs = out / "runs"
    return names <= {STATE_FILE, COPY_FILE, "runs"} and (
        not runs.exists() or runs.is_dir() and all(TEMPORARY.match(p.name) for p in runs.iterdir()))


def _clear_stub(out: Path) -> None:
    for name in (STATE_FILE, COPY_FILE):
        with contextlib.suppress(FileNotFoundError, NotADirectoryError):
            (out / name).unlink()


def _copy_campaign_file(campaign: Campaign, out: Path) -> None:
    replace_atomically(out / COPY_FILE, lambda tmp: Path(tmp).write_bytes(campaign.path.read_bytes()))


def _file_sha256(path: Path) -> str | None:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


def _saved_state(out: Path) -> tuple[dict | None, str]:
    """``campaign.json``'s record, or None and why it is not sound."""
    try:
        state = json.loads((out / STATE_FILE).read_bytes())
    except FileNotFoundError:
        return None, f"{STATE_FILE} is missing"
    except OSError as problem:
        return None, f"{STATE_FILE} is unreadable ({problem.strerror or problem})"
    except ValueError:
        return None, f"{STATE_FILE} is damaged (not valid JSON)"
    chunks = state.get("chunks", {}) if isinstance(state, dict) else None
    if not (isinstance(chunks, dict) and isinstance(state.get("sha256"), str)
            and all(isinstance(e, dict) for e in chunks.values())):
        return None, f"{STATE_FILE} is damaged (not a campaign record)"
    return state, ""


def _open(campaign: Campaign, out: Path, flag: str) -> tuple[dict, list[str]]:
    """The manifest entries of the campaign in ``out``, and what is wrong with its campaign
    files; a :class:`CampaignError` if ``out`` is not this campaign's, or cannot be told."""
    state, why = _saved_state(out)
    copy = _file_sha256(out / COPY_FILE)
    if state is None:
        if copy is None and not (out / STATE_FILE).exists():
            raise CampaignError(f"{flag}: {out} holds no campaign ({STATE_FILE} is missing)"
                                + ("; run without --resume to start it" if flag == "--resume" else ""))
        if copy != campaign.sha256:
            raise CampaignError(f"{out}: {why}, and its {COPY_FILE} is not {campaign.path}, so which campaign it "
                                f"holds cannot be told; start {campaign.path} in another --out")
        return {}, [why]
    if state["sha256"] != campaign.sha256:
        raise CampaignError(f"{flag}: {campaign.path} differs from the campaign file that started {out} "
                            f"({state.get('file')}, sha256 {state['sha256'][:12]}…); {flag[2:]} "
                            "with that file, or start the new one in another --out")
    return state.get("chunks", {}), [] if copy == campaign.sha256 else [f"{COPY_FILE} is missing or changed"]


def verify_chunks(campaign: Campaign, out: Path, entries: dict) -> tuple[dict, dict]:
    """The chunks in ``out`` that are sound (name -> manifest entry) and the faulty ones
    (name -> why: unreadable, from another campaign, ...); a listed chunk is checked by its
    SHA-256, an unlisted one by its identity and rows. Chunks never written are in neither."""
    sound, faults, schema = {}, {}, chunk_schema(campaign)
    for chunk in campaign.chunks() if (out / "runs").is_dir() or entries else ():
        entry = entries.get(chunk.name)
        try:
            data = (out / "runs" / chunk.name).read_bytes()
        except FileNotFoundError:
            if entry is not None:
                faults[chunk.name] = "missing"
            continue
        except OSError:
            faults[chunk.name] = "unreadable"
            continue
        sha256 = hashlib.sha256(data).hexdigest()
        listed = entry == _entry(chunk, sha256) and _has_columns(data, schema)   # not an older version's
        fault = None if listed else _fault(campaign, chunk, data, entry)
        if fault:
            faults[chunk.name] = fault
        else:
            sound[chunk.name] = _entry(chunk, sha256)
    return sound, faults


def _has_columns(data: bytes, schema: pa.Schema) -> bool:
    pa, pq = _arrow()
    try:
        return pq.read_schema(pa.BufferReader(data)).equals(schema)
    except Exception:                     # unreadable: _fault says so
        return False


def _fault(campaign: Campaign, chunk: Chunk, data: bytes, entry: dict | None) -> str | None:
    """Why a chunk file that is not as listed is not this campaign's chunk (None: it is)."""
    pa, pq = _arrow()
    if not data:
        return "empty"
    try:
        table = pq.read_table(pa.BufferReader(data))
    except Exception:                     # whatever the reader makes of garbage: unreadable
        return "unreadable"
    try:
        identity = json.loads(table.schema.metadata[IDENTITY])
    except (TypeError, KeyError, ValueError):
        return "no campaign identity"
    if not isinstance(identity, dict) or (identity.get("campaign_sha256"), identity.get("seed")) != (
            campaign.sha256, campaign.seed):
        return "from another campaign"
    if identity != chunk_identity(campaign, chunk):
        return "another chunk's runs"
    if not table.schema.equals(chunk_schema(campaign)):
        return "wrong columns"
    if not (np.array_equal(table.column("run").to_numpy(), np.arange(chunk.first, chunk.first + chunk.count))
            and np.all(table.column("cell").to_numpy() == chunk.cell.index)):
        return "wrong rows"
    return "changed since it was written (SHA-256)" if entry is not None else None


def chunks_saved(campaign: Campaign, out: Path) -> int:
    """The chunks in ``out`` that verify (what an interrupted campaign keeps)."""
    state, _ = _saved_state(out)
    return len(verify_chunks(campaign, out, (state or {}).get("chunks", {}))[0])


def resume_problem(campaign: Campaign, out: Path) -> str | None:
    """Why ``--resume`` could not work in ``out`` (None: it can)."""
    state, why = _saved_state(out)
    if state is None:
        return why
    if state["sha256"] != campaign.sha256 or _file_sha256(out / COPY_FILE) != campaign.sha256:
        return f"{COPY_FILE} or {STATE_FILE} is not this campaign's"
    if not all(os.access(p, os.W_OK | os.X_OK) for p in (out, out / "runs") if p.exists()):
        return f"{out} is not writable"
    return None


def verify(campaign: Campaign, out: Path) -> tuple[int, list[str]]:
    """Check a finished folder without running anything: the chunks that verify, and what
    is wrong (each bad or missing chunk, a summary that does not match the runs, a missing
    figure); no problem means the folder is whole."""
    entries, problems = _open(campaign, out, "--verify")
    sound, faults = verify_chunks(campaign, out, entries)
    bad = [f"{c.name} ({faults.get(c.name, 'missing')})" for c in campaign.chunks() if c.name not in sound]
    names = {c.name for c in campaign.chunks()}
    extra = sorted(p.name for p in (out / "runs").glob("*.parquet") if p.name not in names)
    problems += bad + [f"runs/{name} (not a chunk of this campaign)" for name in extra]
    problems += _summary_problems(campaign, out) if not bad else ["summary not checked (chunks are missing)"]
    return len(sound), problems


def _summary_problems(campaign: Campaign, out: Path) -> list[str]:
    _, pq = _arrow()
    summary, flat = _summaries(campaign, read_runs(out, campaign))
    problems = []
    try:
        whole = json.loads((out / "summary.json").read_bytes()) == strict(summary)
    except (OSError, ValueError):
        whole = False
    if not whole:
        problems.append("summary.json does not match the runs")
    try:
        whole = strict(pq.read_table(out / "summary.parquet").to_pylist()) == strict(flat)
    except Exception:                     # an unreadable file does not match
        whole = False
    if not whole:
        problems.append("summary.parquet does not match the runs")
    figures = ["overview.png"] + [f"figures/cell-{c.index:04d}.png" for c in campaign.cells]
    missing = [f for f in figures if not ((out / f).is_file() and (out / f).stat().st_size)]
    if missing:
        problems.append("missing figures: " + _listed(missing))
    return problems


def _listed(items: list[str], limit: int = 10) -> str:
    more = f", and {len(items) - limit} more" if len(items) > limit else ""
    return ", ".join(items[:limit]) + more


def _note(message: str) -> None:
    print(f"smamuscle: {message}", file=sys.stderr, flush=True)


def read_runs(out: Path, campaign: Campaign | None = None) -> pa.Table:
    """Every run in ``out`` (only ``campaign``'s chunks, if given), sorted by cell and run."""
    # imported here: pyarrow.dataset imports pandas (0.5 s), which a Monte Carlo worker never needs
    import pyarrow.dataset as ds
    out = Path(out)
    source = out / "runs" if campaign is None else [str(out / "runs" / c.name) for c in campaign.chunks()]
    table = ds.dataset(source, format="parquet").to_table()
    return table.sort_by([("cell", "ascending"), ("run", "ascending")])


def _statistics(values: np.ndarray) -> dict:
    """Over the finite values (all None without: a plant without physics has no energy)."""
    values = values[np.isfinite(values)]
    if values.size == 0:
        return {"median": None, "mean": None, "p90": None, "p99": None, "max": None}
    return {"median": float(np.median(values)), "mean": float(np.mean(values)),
            "p90": float(np.percentile(values, 90)), "p99": float(np.percentile(values, 99)),
            "max": float(np.max(values))}


def _summaries(campaign: Campaign, table: pa.Table) -> tuple[dict, list[dict]]:
    """``summary.json``'s content and ``summary.parquet``'s rows, from the runs (by cell and run)."""
    edges = np.searchsorted(table.column("cell").to_numpy(), np.arange(len(campaign.cells) + 1))
    columns = {k: table.column(k).to_numpy() for k in ("settling_step", *SUMMARISED)}
    cells: list[dict[str, Any]] = []
    for cell in campaign.cells:
        rows = slice(edges[cell.index], edges[cell.index + 1])
        stats = {k: v for k, v in metrics.settling_statistics(columns["settling_step"][rows]).items()
                 if k != "histogram"}
        cells.append({"cell": cell.index, "label": cell.label, "parameters": cell.parameters,
                      "runs": int(rows.stop - rows.start), "settling_step": stats,
                      **{k: _statistics(columns[k][rows]) for k in SUMMARISED}})
    flat = []
    for c in cells:
        row = {"cell": c["cell"], **{a: axis_value(campaign.cells[c["cell"]], a) for a in campaign.axes},
               "runs": c["runs"]}
        for metric in ("settling_step", *SUMMARISED):
            row.update({f"{metric}_{k}": v for k, v in c[metric].items()})
        flat.append(row)
    return {"campaign": campaign.describe(), "cells": cells}, flat


def summarise(campaign: Campaign, out: Path) -> dict:
    """``summary.json`` and ``summary.parquet`` from the runs in ``out``; returns the summary."""
    pa, pq = _arrow()
    summary, flat = _summaries(campaign, read_runs(out, campaign))
    write_json(out / "summary.json", summary)
    replace_atomically(out / "summary.parquet", lambda tmp: pq.write_table(pa.Table.from_pylist(flat), tmp))
    return summary


# --- running a campaign --------------------------------------------------------------------

def run(campaign: Campaign, out: Path, executor, resume: bool = False, progress: bool = True) -> dict:
    """Run every chunk not yet (soundly) in ``out`` on ``executor``, then summarise (the
    figures are :func:`smamuscle.viz.figures.campaign_figures`)."""
    from .progress import ProgressBar
    out = Path(out)
    manifest, todo = prepare(campaign, out, resume)
    left = {cell.index: 0 for cell in campaign.cells}
    for chunk in todo:
        left[chunk.cell.index] += 1
    total = campaign.runs * len(campaign.cells)
    task = functools.partial(run_chunk, seed=campaign.seed, steps=campaign.steps)
    try:
        with ProgressBar(total, "runs", progress, description="campaign") as bar:
            finished = total - sum(c.count for c in todo)
            bar.set_done(finished)
            for chunk, result in executor.results(task, todo):
                manifest.add(chunk.name, write_chunk(out / "runs", chunk_table(campaign, chunk, result), chunk))
                finished += chunk.count
                left[chunk.cell.index] -= 1
                bar.set_done(finished)
                bar.note(f"cells {sum(n == 0 for n in left.values())}/{len(left)}")
    finally:
        with contextlib.suppress(OSError):      # a full disk: unlisted chunks are verified by content
            manifest.save()
    return summarise(campaign, out)
