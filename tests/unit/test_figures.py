"""Figures a reviewer would accept: units on the axes, the estimate beside the measurement,
markers only where they mean something, legends clear of the data."""
import numpy as np
import pytest

from smamuscle import catalog, reference
from smamuscle.montecarlo import montecarlo
from smamuscle.simulate import simulate
from smamuscle.trace import Trace
from smamuscle.viz.figures import histogram_figure, plot_histograms, plot_trace, trace_figure


def _trace(y_ref, unit="mm", period=0.6):
    n = len(y_ref)
    y = np.asarray(y_ref, float)[:, None] * 0.99
    counts = np.zeros((n, 1, 2))
    return Trace(y, np.asarray(y_ref, float), counts, counts, None, np.zeros((n, 1, 2)),
                 {"output_unit": unit, "control_period_s": period, "plant_states": ["R", "C"]},
                 estimated_output=y * 1.01, prediction=y)


def _labels(ax):
    return [t.get_text() for t in ax.get_legend().get_texts()]


def _legends_clear_of_the_data(fig):
    fig.canvas.draw()
    for ax in fig.axes:
        legend = ax.get_legend()
        if legend is not None:
            assert not legend.get_window_extent().overlaps(ax.get_window_extent()), _labels(ax)


def test_a_staircase_has_units_steps_and_no_settling_marker():
    trace = _trace(reference.staircase(0.5, 0.75, 3, 4).values(12))
    fig = trace_figure(trace)
    top, bottom = fig.axes[:2]
    assert top.get_ylabel() == "lift (mm)" and bottom.get_xlabel() == "control step"
    assert any("time (s)" in ax.get_xlabel() for ax in top.child_axes)
    labels = _labels(top)
    assert "estimate H·N̂" in labels and "y_ref" in labels
    assert not any("settled" in s or "±2 %" in s for s in labels)
    _legends_clear_of_the_data(fig)


def test_a_constant_reference_shows_its_band_and_settling():
    trace = simulate(catalog.load("paper-kalman"), seed=0)
    fig = trace_figure(trace)
    top = fig.axes[0]
    assert top.get_ylabel() == "output (unit forces)" and not top.child_axes    # no time scale
    labels = _labels(top)
    assert "±2 % of y_ref" in labels and any(s.startswith("settled at step") for s in labels)
    _legends_clear_of_the_data(fig)


def test_histograms_state_the_unsettled_and_survive_a_campaign_where_none_settles(tmp_path):
    sc = catalog.load("paper-two-state")
    some = montecarlo(sc, 200, seed=1, n_steps=12)
    none = montecarlo(sc, 5, seed=1, n_steps=2)
    fig = histogram_figure({"short": some})
    (label,) = _labels(fig.axes[0])
    assert f"unsettled {some.settling_statistics['unsettled']} of 200" in label
    _legends_clear_of_the_data(fig)
    empty = histogram_figure({"none": none})
    assert _labels(empty.axes[0]) == ["none: no run settled within 2 steps"]
    assert "no run settled" in [t.get_text() for t in empty.axes[0].texts]
    both = histogram_figure({"short": some, "none": none})
    assert len(_labels(both.axes[0])) == 2 and not both.axes[0].texts
    _legends_clear_of_the_data(both)
    plot_histograms({"none": none}, tmp_path / "none.png")
    plot_trace(_trace([1.0, 2.0]), tmp_path / "t.png")
    assert (tmp_path / "none.png").read_bytes()[:4] == (tmp_path / "t.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("unit,label", [("N", "load-cell force (N)"), ("mm", "lift (mm)")])
def test_output_axis_labels(unit, label):
    assert trace_figure(_trace([1.0, 1.0], unit=unit)).axes[0].get_ylabel() == label
