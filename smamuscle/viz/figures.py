"""PNG figures of traces and Monte Carlo campaigns (the paper's Figs. 5-7)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

OUTPUT_LABELS = {"N": "load-cell force (N)", "mm": "lift (mm)", "deg": "joint angle (deg)"}


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def output_label(unit: str | None) -> str:
    """An axis label with the output's unit: ``load-cell force (N)``, ``lift (mm)``, ..."""
    return OUTPUT_LABELS.get(unit or "", f"output ({unit})" if unit else "output")


def _time_axes(top, bottom, trace) -> None:
    """Control steps below, and seconds above when the plant has a control period."""
    bottom.set_xlabel("control step")
    period = trace.metadata.get("control_period_s")
    if period:
        seconds = top.secondary_xaxis("top", functions=(lambda t: t * period, lambda s: s / period))
        seconds.set_xlabel(f"time (s), control period {period:g} s")


def plot_trace(trace, path, title: str | None = None) -> None:
    """:func:`trace_figure` as a PNG file."""
    _save(trace_figure(trace, title), path)


def plot_histograms(results: dict, path) -> None:
    """:func:`histogram_figure` as a PNG file."""
    _save(histogram_figure(results), path)


def _save(fig, path) -> None:
    fig.savefig(path, format="png", dpi=120)
    _pyplot().close(fig)


def trace_figure(trace, title: str | None = None):
    """Output, its estimate H·N̂ and y_ref (top), true counts per state (bottom), of run 0 (Figs. 5-6).

    The ±2 % band and the settling marker are drawn for a constant reference only.
    """
    plt = _pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8.5, 5.5), sharex=True, layout="constrained")
    t = np.arange(trace.n_steps)
    top.step(t, trace.y[:, 0], where="post", label="measured y")
    if trace.estimated_output is not None:
        top.step(t, trace.estimated_output[:, 0], where="post", ls=":", color="C2", label="estimate H·N̂")
    top.step(t, trace.y_ref, where="post", color="k", ls="--", lw=1, label="y_ref")
    if not trace.is_tracking:
        relative, absolute = trace.band
        half = relative * np.abs(trace.y_ref) + absolute
        top.fill_between(t, trace.y_ref - half, trace.y_ref + half, step="post", color="k", alpha=0.1,
                         label=f"±{absolute:g} {trace.metadata.get('output_unit')}" if absolute
                         else f"±{100 * relative:g} % of y_ref")
        settling = int(trace.settling_step()[0])
        if settling >= 0:
            top.axvline(settling, color="C3", lw=1, label=f"settled at step {settling}")
    top.set_ylabel(output_label(trace.metadata.get("output_unit")))
    top.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    top.set_title(title or trace.metadata.get("scenario", ""))
    names = trace.metadata.get("plant_states") or [f"state {i}" for i in range(trace.counts.shape[-1])]
    for i, name in enumerate(names):
        bottom.step(t, trace.counts[:, 0, i], where="post", label=name)
    bottom.set_ylabel("units in state")
    bottom.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, title="true counts",
                  title_fontsize=8)
    _time_axes(top, bottom, trace)
    return fig


def histogram_figure(results: dict):
    """Settling-step histograms of Monte Carlo results, name -> MonteCarloResult (Fig. 7).

    Each label gives the median, p90, max and the unsettled runs; a campaign in which no
    run settled says so instead of drawing an empty curve.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8.5, 4.2), layout="constrained")
    settled = 0
    for k, (name, result) in enumerate(results.items()):
        s, counts = result.settling_statistics, np.asarray(result.histogram)
        if s["median"] is None:       # a legend entry without a curve
            ax.plot([], [], " ", label=f"{name}: no run settled within {result.horizon_steps} steps")
            continue
        settled += 1
        label = (f"{name}: median {s['median']:g}, p90 {s['p90']:g}, max {s['max']}, "
                 f"unsettled {s['unsettled']} of {result.runs}")
        ax.step(np.arange(counts.size), counts, where="mid", color=f"C{k}", label=label)
    if not settled:
        ax.text(0.5, 0.5, "no run settled", transform=ax.transAxes, ha="center", va="center", fontsize=11)
    ax.set_xlabel("settling step (first of 3 consecutive samples within 2 % of y_ref)")
    ax.set_ylabel("runs")
    first = next(iter(results.values()))
    ax.set_title(f"{first.runs} runs per policy, seed {first.seed}, horizon {first.horizon_steps} steps")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), fontsize=8)
    return fig


def campaign_figures(campaign, out, summary: dict, runs) -> None:
    """One settling histogram per cell (``figures/cell-NNNN.png``) and ``overview.png``: the
    median and p90 settling step against the first axis, one line per other combination."""
    from ..files import replace_atomically
    folder = Path(out) / "figures"
    folder.mkdir(exist_ok=True)
    cell_of, settling = runs.column("cell").to_numpy(), runs.column("settling_step").to_numpy()
    for c in summary["cells"]:
        fig = _cell_histogram(c, settling[cell_of == c["cell"]])
        replace_atomically(folder / f"cell-{c['cell']:04d}.png", lambda tmp, fig=fig: _save(fig, tmp))
    fig = _overview(campaign, summary)
    replace_atomically(Path(out) / "overview.png", lambda tmp: _save(fig, tmp))


def _label(parameters: dict) -> str:
    return ", ".join(v if k == "" else f"{k}={Path(v).name if k == 'scenario' else v}" for k, v in parameters.items())


def _cell_histogram(cell: dict, settling: np.ndarray):
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 3.6), layout="constrained")
    settled = settling[settling >= 0]
    s = cell["settling_step"]
    if settled.size:
        ax.hist(settled, bins=np.arange(settled.max() + 2) - 0.5, color="C0")
        ax.set_title(f"median {s['median']:g}, p90 {s['p90']:g}, max {s['max']}, unsettled {s['unsettled']} "
                     f"of {cell['runs']}", fontsize=9)
    else:
        ax.text(0.5, 0.5, "no run settled", transform=ax.transAxes, ha="center", va="center")
    ax.set_xlabel("settling step")
    ax.set_ylabel("runs")
    fig.suptitle(f"cell {cell['cell']}: {_label(cell['parameters'])}", fontsize=9)
    return fig


def _overview(campaign, summary: dict):
    """Median (solid) and p90 (dashed) settling step against the first axis."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8.5, 4.5), layout="constrained")
    axes = [a for a in campaign.axes if a != "label"] or ["scenario"]
    first = axes[0]
    # one line per label (if the [[cells]] have them) and combination of the other grid axes
    others = [a for a in campaign.grid_axes if a != first] if "label" in campaign.axes else axes[1:]
    groups: dict = {}
    for c in summary["cells"]:
        key = tuple((k, c["parameters"].get(k)) for k in others)
        key = ((("", c["label"]),) if c["label"] else ()) + key
        groups.setdefault(key, []).append(c)
    numeric = all(isinstance(c["parameters"].get(first), (int, float)) for c in summary["cells"])
    names = sorted({str(c["parameters"].get(first)) for c in summary["cells"]})
    for k, (key, cells) in enumerate(groups.items()):
        cells = sorted(cells, key=lambda c: c["parameters"].get(first) if numeric else str(c["parameters"].get(first)))
        x = [c["parameters"].get(first) if numeric else names.index(str(c["parameters"].get(first))) for c in cells]
        median = [c["settling_step"]["median"] for c in cells]
        p90 = [c["settling_step"]["p90"] for c in cells]
        label = _label(dict(key)) or "settling step"
        ax.plot(x, [np.nan if v is None else v for v in median], "o-", color=f"C{k % 10}", label=label)
        ax.plot(x, [np.nan if v is None else v for v in p90], "o--", color=f"C{k % 10}", alpha=0.6)
    if numeric and len({c["parameters"].get(first) for c in summary["cells"]}) > 2:
        values = [c["parameters"].get(first) for c in summary["cells"]]
        if min(values) > 0 and max(values) / min(values) >= 20:
            ax.set_xscale("log")
    if not numeric:
        ax.set_xticks(range(len(names)), [Path(n).name for n in names])
    ax.set_xlabel(first)
    ax.set_ylabel("settling step: median (solid), p90 (dashed)")
    ax.set_title(f"{campaign.path.name}: {campaign.runs} runs per cell, seed {campaign.seed}", fontsize=10)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return fig
