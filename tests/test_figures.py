"""The run's and the data bundle's figures: clock time, titles, every step, station labels."""

from __future__ import annotations

import numpy as np
import pytest

from wdrmpc.runner import run

SMALL = {"periods": 3, "horizon": 3, "tests": 50, "rounds": 1, "static_samples": 6}


@pytest.fixture(scope="module")
def result():
    return run("paper-38bus", **SMALL)


def _tick_labels(ax) -> list[str]:
    ax.figure.canvas.draw()
    return [t.get_text() for t in ax.get_xticklabels() if t.get_text()]


def test_time_axes_show_clock_time_from_the_start_hour(result) -> None:
    # paper-38bus starts at 08:00
    for fig in (result.plot_soc(), result.plot_charging_power(), result.plot_power()):
        ax = fig.axes[0]
        labels = _tick_labels(ax)
        assert "08:00" in labels, labels
        assert ax.get_xlabel() == "time of day"


def test_power_figure_has_a_title(result) -> None:
    title = result.plot_power().get_suptitle()
    assert "case38si" in title
    assert "wdr-mpc" in title


def test_last_battery_power_step_is_drawn(result) -> None:
    ax = result.plot_charging_power().axes[0]
    line = ax.get_lines()[0]  # nominal P^B
    x = np.asarray(line.get_xdata())
    # the last slot (starting at 2 h after the start) is drawn to its end, 3 h
    assert x.max() == pytest.approx(SMALL["periods"] * 1.0)
    np.testing.assert_array_equal(np.asarray(line.get_ydata())[-2:],
                                  result.loop.pb[-1, 0])


def test_data_figure_labels_stations_by_bus() -> None:
    from wdrmpc.config import load_config, with_overrides
    from wdrmpc.data import from_config
    from wdrmpc.data._bundle import plot_profiles

    cfg = with_overrides(load_config("paper-38bus"), **{k: SMALL[k] for k in
                                                         ("periods", "horizon")})
    data = from_config(cfg, np.random.default_rng(0))
    fig = plot_profiles(data)
    labels = [t.get_text() for t in fig.axes[3].get_legend().get_texts()]
    assert labels == ["station at bus 2"]
    assert "08:00" in _tick_labels(fig.axes[3])
