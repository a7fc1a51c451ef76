"""plot-planes draws the planes: normalised plane coordinates, diagonals, time colouring.

Rows are built by hand with bounds chosen so that the normalised coordinates are known
(value at 1/4, 1/2, ... of its bound interval); no recording or ROS is needed.
"""
from __future__ import annotations

import numpy as np
import pytest

from comm_planner.io.planes_plot import planes_figure


def row(t_s: float, pride: float, inquiry: float, prejudice: float, pair: str = 'S1') -> dict:
    return {'pair_id': pair, 'valid': True, 't_s': t_s, 'pride': pride, 'pride_min': -1.0,
            'pride_max': 3.0, 'inquiry': inquiry, 'inquiry_min': 0.1, 'inquiry_max': 0.3,
            'prejudice': prejudice, 'prejudice_min': 0.0, 'prejudice_max': 0.5,
            'pi_tendency': 0.0, 'pi_intensity': 0.0, 'pp_tendency': 0.0, 'pp_intensity': 0.0}


def test_planes_are_drawn_normalised_with_diagonals_and_time_colours():
    rows = [row(100.0, 0.0, 0.15, 0.5), row(100.5, 2.0, 0.3, 0.125), row(101.0, 5.0, 0.0, 0.25)]
    fig = planes_figure(rows)
    ax_pi, ax_pp = fig.axes[0], fig.axes[1]
    assert ax_pi.get_title() == 'P-I plane' and ax_pp.get_title() == 'P-P plane'
    # pride in [-1, 3]: 0 -> 1/4, 2 -> 3/4, 5 -> clipped to 1
    pride_n = [0.25, 0.75, 1.0]
    np.testing.assert_allclose(ax_pi.collections[0].get_offsets(),
                               np.c_[pride_n, [0.25, 1.0, 0.0]])
    np.testing.assert_allclose(ax_pp.collections[0].get_offsets(),
                               np.c_[pride_n, [1.0, 0.25, 0.5]])
    # coloured by the time since the start of the pair
    np.testing.assert_allclose(ax_pi.collections[0].get_array(), [0.0, 0.5, 1.0])
    for ax in (ax_pi, ax_pp):
        lines = [np.c_[ln.get_xdata(), ln.get_ydata()].tolist() for ln in ax.get_lines()]
        assert [[0, 0], [1, 1]] in lines and [[0, 1], [1, 0]] in lines   # both diagonals
        assert ax.get_xlim() == pytest.approx((-0.05, 1.05))
    # the values over time (raw, not normalised) and the diagonals over time
    titles = [a.get_title() for a in fig.axes]
    assert {'P-I values', 'P-P values', 'P-I diagonals', 'P-P diagonals'} <= set(titles)
    ax_v = fig.axes[titles.index('P-I values')]
    pride_line = next(ln for ln in ax_v.get_lines() if ln.get_label() == 'pride')
    np.testing.assert_allclose(pride_line.get_ydata(), [0.0, 2.0, 5.0])


def test_each_pair_starts_its_own_clock():
    rows = [row(10.0, 0.0, 0.2, 0.1, 'A'), row(11.0, 1.0, 0.2, 0.1, 'A'),
            row(50.0, 1.0, 0.2, 0.1, 'B'), row(50.2, 3.0, 0.2, 0.1, 'B')]
    fig = planes_figure(rows)
    arrays = [c.get_array().tolist() for c in fig.axes[0].collections]
    assert arrays == [[0.0, 1.0], [0.0, pytest.approx(0.2)]]
