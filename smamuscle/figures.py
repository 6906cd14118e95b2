"""PNG figures of traces and Monte Carlo campaigns (the paper's Figs. 5-7)."""
from __future__ import annotations

import numpy as np


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_trace(trace, path, title: str | None = None) -> None:
    """Output vs reference (top) and true counts per state (bottom) of run 0 (Figs. 5-6)."""
    plt = _pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    t = np.arange(trace.n_steps)
    top.step(t, trace.y[:, 0], where="post", label="measured y")
    top.plot(t, trace.y_ref, "k--", label="y_ref")
    top.fill_between(t, 0.98 * trace.y_ref, 1.02 * trace.y_ref, color="k", alpha=0.1, label="±2 %")
    settling = int(trace.settling_step()[0])
    if settling >= 0:
        top.axvline(settling, color="C3", lw=1, label=f"settled at step {settling}")
    top.set_ylabel("output")
    top.legend(loc="lower right", fontsize=8)
    top.set_title(title or trace.metadata.get("scenario", ""))
    names = trace.metadata.get("plant_states") or [f"state {i}" for i in range(trace.counts.shape[-1])]
    for i, name in enumerate(names):
        bottom.step(t, trace.counts[:, 0, i], where="post", label=name)
    bottom.set_xlabel("control step")
    bottom.set_ylabel("agents")
    bottom.legend(ncol=len(names), fontsize=8)
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=120)
    plt.close(fig)


def plot_histograms(summaries: dict, path) -> None:
    """Settling-step histograms of one or more Monte Carlo summaries (Fig. 7)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, summary in summaries.items():
        counts = np.asarray(summary["histogram"])
        s = summary["settling_step"]
        label = (f"{name}: no run settled" if s["median"] is None else
                 f"{name}: median {s['median']:g}, p90 {s['p90']:g}, max {s['max']}")
        ax.step(np.arange(counts.size), counts, where="mid", label=label)
    ax.set_xlabel("settling step (3 consecutive samples within 2 % of y_ref)")
    ax.set_ylabel("runs")
    ax.set_title(f"{next(iter(summaries.values()))['runs']} runs per policy")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=120)
    plt.close(fig)
