"""Campaigns: parameter sweeps from a TOML file, run in chunks that survive interruption.

A campaign file names a scenario (a registered name or a scenario script), ``runs`` per
cell, a root ``seed``, an optional horizon ``steps`` and the cells: fixed parameters in
``[set]``, a ``[grid]`` (every combination of its lists is a cell; ``scenario`` may be
an axis) and/or explicit ``[[cells]]`` tables (each combined with every grid combination,
for values that go together, such as n_units and a reachable y_ref; a table's ``label``
names its series in the overview figure and is a column of the results). Every cell uses the campaign's seed, so
run k of a cell is ``smamuscle run SCENARIO --set ... --seed SEED --run-index k`` in
every cell (common random numbers, which pair the comparisons between cells).

The runs of a cell are split into chunks of ``chunk_runs``; each chunk is one task for an
executor (:mod:`smamuscle.executors`) and, once done, one Parquet file in ``DIR/runs/``
written atomically. A chunk file that exists is done, so ``--resume`` runs the others
and the results equal an uninterrupted run's. Per run: ``settling_step`` (−1 if
unsettled), ``overshoot`` (before settling, as a fraction of y_ref), ``rms_error`` and
``steps`` (over the steps simulated: up to settling + 2 for a constant reference, the
whole horizon for a tracking one), ``nis_mean``, plus one column per axis.
"""
from __future__ import annotations

import functools
import hashlib
import itertools
import json
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq

from . import catalog, metrics
from .files import replace_atomically, write_json
from .params import ParameterError

KEYS = ("scenario", "runs", "seed", "steps", "chunk_runs", "set", "grid", "cells")
DEFAULT_CHUNK_RUNS = 100
#: the columns of every run, beside the axes
RUN_COLUMNS = ("cell", "run", "settling_step", "overshoot", "rms_error", "steps", "nis_mean")
#: parameters an executor sets (they change how fast a run goes, never what it gives)
EXECUTION_PARAMETERS = ("n_threads",)


class CampaignError(ValueError):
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
    """A checked campaign file: its cells and how their runs are chunked."""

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

    def chunks(self) -> list[Chunk]:
        return [Chunk(cell, first, min(self.chunk_runs, self.runs - first))
                for cell in self.cells for first in range(0, self.runs, self.chunk_runs)]

    def describe(self) -> dict:
        """The ``campaign`` entry of ``summary.json``."""
        return {"file": self.path.name, "sha256": self.sha256, "runs": self.runs, "seed": self.seed,
                "steps": self.steps, "chunk_runs": self.chunk_runs, "axes": list(self.axes), "set": dict(self.fixed),
                "cells": len(self.cells)}


# --- reading and checking the file ---------------------------------------------------------

def load(path) -> Campaign:
    """Read and check a campaign file; every cell's scenario is built once, so any bad name
    or value is a :class:`CampaignError` before anything runs."""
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
    combos = _combinations(grid, listed, where)
    axes = tuple(dict.fromkeys(k for combo, _ in combos for k in combo))
    cells = []
    for index, (combo, line) in enumerate(combos):
        name = combo.get("scenario", scenario)
        if name is None:
            raise where.error("scenario", "", "no scenario: set scenario = NAME (or list it under [grid])")
        if not isinstance(name, str):
            raise CampaignError(f"{path}:{line}: scenario {name!r} must be a scenario name or a script path, "
                                "in quotes")
        twice = sorted(set(fixed) & set(combo))
        if twice:
            raise where.error(twice[0], "set", f"{twice[0]} is set in [set] and varied too; keep one")
        label = combo.get("label", "")
        if not isinstance(label, str):
            raise where.error("label", "", "a cell's label must be a string, e.g. label = \"1 % noise\"", line=line)
        values = {**fixed, **{k: v for k, v in combo.items() if k not in ("scenario", "label")}}
        cells.append(Cell(index, _scenario_reference(name, path), tuple(values.items()), line, label))
    per_table = max(1, len(cells) // (len(listed) if listed else 1))
    for cell in cells:
        _check_cell(cell, where, f"cells[{cell.index // per_table}]" if listed else "grid")
    return Campaign(path, hashlib.sha256(raw).hexdigest(), runs, seed, steps, chunk_runs, axes, tuple(grid),
                    tuple(cells), tuple(fixed.items()), tuple((a, _axis_type(cells, a)) for a in axes))


def _axis_type(cells, axis: str) -> str:
    """The type of an axis's column: its parameter's, or text if the scenarios disagree."""
    if axis in ("scenario", "label"):
        return "str"
    types = {catalog.load(c.scenario).parameters.spec(axis).type.__name__ for c in cells}
    return types.pop() if len(types) == 1 else "str"


def _combinations(grid: dict, listed, where) -> list[tuple[dict, int]]:
    """Each cell's varying values and the line that defines it: every [[cells]] table (or
    none) combined with every combination of the [grid]."""
    tables = [({}, 1)] if listed is None else [(dict(c), where.table_line(f"cells[{k}]"))
                                               for k, c in enumerate(listed)]
    names = list(grid)
    combos = [dict(zip(names, values)) for values in itertools.product(*grid.values())]
    cells = []
    for table, line in tables:
        for combo in combos:
            twice = sorted(set(table) & set(combo))
            if twice:
                raise where.error(twice[0], "grid", f"{twice[0]} is both a [grid] axis and set in [[cells]]; "
                                  "keep one")
            cells.append(({**table, **combo}, line if listed is not None else where.table_line("grid")))
    return cells


def _scenario_reference(name: str, campaign_path: Path) -> str:
    """A registered name as is; a script path relative to the campaign file, made absolute."""
    if name in catalog.CATALOG or not name.endswith(".py"):
        return name
    script = Path(name)
    return str(script if script.is_absolute() else (campaign_path.parent / script).resolve())


def _check_cell(cell: Cell, where, table: str) -> None:
    try:
        scenario = catalog.load(cell.scenario)
    except Exception as problem:  # a script that fails to load
        line = where.line_of("scenario", table) or where.line_of("scenario", "grid") or where.line_of("scenario", "")
        raise CampaignError(f"{where.path}:{line or 1}: scenario {cell.scenario!r}: {problem}") from None
    for name, value in cell.values:
        try:
            scenario.with_parameters(**{name: value})
        except ParameterError as problem:
            raise where.error(name, _table_of(name, table, where), str(problem)) from None
    try:
        build(cell)
    except ValueError as problem:
        shown = ", ".join(f"{k}={v}" for k, v in cell.parameters.items())
        raise CampaignError(f"{where.path}:{cell.line}: cell {cell.index} ({shown}): {problem}") from None


def _table_of(name: str, table: str, where) -> str:
    return table if where.line_of(name, table) else "set"


@functools.lru_cache(maxsize=8)
def build(cell: Cell, n_threads: int | None = None):
    """The cell's scenario and setup, built once per process (a worker compiles its own
    MuJoCo model from the scene and parameters)."""
    scenario = catalog.load(cell.scenario).with_parameters(**dict(cell.values))
    if n_threads is not None and "n_threads" in scenario.parameters:
        run_as = scenario.with_parameters(n_threads=n_threads)
    else:
        run_as = scenario
    return scenario, run_as.setup()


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

    def table_line(self, table: str) -> int:
        for number, current, line in self._tables():
            if current == table and line is None:
                return number
        return 1

    def error(self, key: str, table: str, message: str, line: int | None = None) -> CampaignError:
        line = line or self.line_of(key, table) or (self.table_line(table) if table else 1)
        return CampaignError(f"{self.path}:{line}: {message}")


# --- running one chunk ---------------------------------------------------------------------

def run_chunk(chunk: Chunk, n_threads: int | None, seed: int, steps: int | None) -> dict:
    """The per-run results of ``chunk`` (plain arrays; pure: no file is touched);
    ``n_threads`` is the executor's, for a physics plant (results do not depend on it)."""
    from .montecarlo import run_batch
    _, setup = build(chunk.cell, n_threads)
    y_ref = setup.reference_values(steps or setup.horizon)
    runs = np.arange(chunk.first, chunk.first + chunk.count)
    result = run_batch(setup, y_ref, seed, runs, retire=not metrics.is_tracking(y_ref))
    return {"run": runs, **{k: result[k] for k in ("settling_step", "overshoot", "rms_error", "steps",
                                                       "nis_mean")}}


def chunk_table(campaign: Campaign, chunk: Chunk, result: dict) -> pa.Table:
    """One chunk's rows: the run columns and one column per axis (typed by its parameter)."""
    n = chunk.count
    columns = {"cell": pa.array(np.full(n, chunk.cell.index, dtype=np.int32)),
               "run": pa.array(result["run"].astype(np.int64)),
               "settling_step": pa.array(result["settling_step"].astype(np.int32)),
               "overshoot": pa.array(result["overshoot"].astype(np.float64)),
               "rms_error": pa.array(result["rms_error"].astype(np.float64)),
               "steps": pa.array(result["steps"].astype(np.int32)),
               "nis_mean": pa.array(result["nis_mean"].astype(np.float64))}
    for axis, kind in campaign.axis_types:
        value = axis_value(chunk.cell, axis)
        columns[axis] = pa.array([str(value) if kind == "str" else value] * n, type=ARROW_TYPES[kind])
    return pa.table(columns)


ARROW_TYPES = {"int": pa.int64(), "float": pa.float64(), "bool": pa.bool_(), "str": pa.string()}


def axis_value(cell: Cell, axis: str):
    """The cell's value of an axis: its scenario, or the (typed) parameter value."""
    if axis in ("scenario", "label"):
        return getattr(cell, axis)
    return catalog.load(cell.scenario).parameters.with_values(**dict(cell.values))[axis]


def write_chunk(directory: Path, table: pa.Table, chunk: Chunk) -> None:
    """``DIR/runs/<chunk>.parquet``, atomically (a reader never sees half a chunk)."""
    replace_atomically(directory / chunk.name, lambda tmp: pq.write_table(table, tmp))


# --- the output folder ---------------------------------------------------------------------

STATE_FILE = "campaign.json"


def prepare(campaign: Campaign, out: Path, resume: bool) -> set[str]:
    """Create or reopen ``out``; returns the names of the chunks already done."""
    state = out / STATE_FILE
    if resume:
        if not state.is_file():
            raise CampaignError(f"--resume: {out} holds no campaign ({STATE_FILE} is missing); run without "
                                "--resume to start it")
        started = json.loads(state.read_text())
        if started.get("sha256") != campaign.sha256:
            raise CampaignError(f"--resume: {campaign.path} differs from the campaign file that started {out} "
                                f"({started.get('file')}, sha256 {str(started.get('sha256'))[:12]}…); resume "
                                "with that file, or start the new one in another --out")
    elif out.exists() and any(out.iterdir()):
        raise CampaignError(f"{out} already exists and is not empty; add --resume to finish the campaign in it, "
                            "or choose another --out")
    (out / "runs").mkdir(parents=True, exist_ok=True)
    if not resume:
        replace_atomically(out / "campaign.toml", lambda tmp: Path(tmp).write_bytes(campaign.path.read_bytes()))
        write_json(state, campaign.describe())
    return {p.name for p in (out / "runs").glob("cell-*.parquet")}


def read_runs(out: Path) -> pa.Table:
    """Every run of the campaign in ``out``, sorted by cell and run."""
    table = ds.dataset(out / "runs", format="parquet").to_table()
    return table.sort_by([("cell", "ascending"), ("run", "ascending")])


def _statistics(values: np.ndarray) -> dict:
    if values.size == 0:
        return {"median": None, "mean": None, "p90": None, "p99": None, "max": None}
    return {"median": float(np.median(values)), "mean": float(np.mean(values)),
            "p90": float(np.percentile(values, 90)), "p99": float(np.percentile(values, 99)),
            "max": float(np.max(values))}


def summarise(campaign: Campaign, out: Path) -> dict:
    """``summary.json`` and ``summary.parquet`` from the runs in ``out``; returns the summary."""
    table = read_runs(out)
    cell_of = table.column("cell").to_numpy()
    cells = []
    for cell in campaign.cells:
        rows = cell_of == cell.index
        settling = table.column("settling_step").to_numpy()[rows]
        stats = {k: v for k, v in metrics.settling_statistics(settling).items() if k != "histogram"}
        cells.append({"cell": cell.index, "label": cell.label, "parameters": cell.parameters, "runs": int(rows.sum()),
                      "settling_step": stats,
                      "overshoot": _statistics(table.column("overshoot").to_numpy()[rows]),
                      "rms_error": _statistics(table.column("rms_error").to_numpy()[rows])})
    summary = {"campaign": campaign.describe(), "cells": cells}
    write_json(out / "summary.json", summary)
    flat = []
    for c in cells:
        row = {"cell": c["cell"], **{a: axis_value(campaign.cells[c["cell"]], a) for a in campaign.axes},
               "runs": c["runs"]}
        for metric in ("settling_step", "overshoot", "rms_error"):
            row.update({f"{metric}_{k}": v for k, v in c[metric].items()})
        flat.append(row)
    replace_atomically(out / "summary.parquet", lambda tmp: pq.write_table(pa.Table.from_pylist(flat), tmp))
    return summary


# --- running a campaign --------------------------------------------------------------------

def run(campaign: Campaign, out: Path, executor, resume: bool = False, progress: bool = True) -> dict:
    """Run every chunk not yet in ``out`` on ``executor``, then summarise (the figures are
    :func:`smamuscle.viz.figures.campaign_figures`)."""
    from .progress import ProgressBar
    out = Path(out)
    done = prepare(campaign, out, resume)
    chunks = campaign.chunks()
    todo = [c for c in chunks if c.name not in done]
    left = {cell.index: 0 for cell in campaign.cells}
    for chunk in todo:
        left[chunk.cell.index] += 1
    total = campaign.runs * len(campaign.cells)
    task = functools.partial(run_chunk, seed=campaign.seed, steps=campaign.steps)
    with ProgressBar(total, "runs", progress, description="campaign") as bar:
        finished = total - sum(c.count for c in todo)
        bar.set_done(finished)
        for chunk, result in executor.results(task, todo):
            write_chunk(out / "runs", chunk_table(campaign, chunk, result), chunk)
            finished += chunk.count
            left[chunk.cell.index] -= 1
            bar.set_done(finished)
            bar.note(f"cells {sum(n == 0 for n in left.values())}/{len(left)}")
    return summarise(campaign, out)


def chunks_saved(out: Path) -> int:
    return len(list((Path(out) / "runs").glob("cell-*.parquet")))
