"""Which cells of the sensor grid lie in the sensor's field of view (the beam evaluate scores).

A cell is in the beam when its centre, at distance ``r`` and bearing ``α`` from the sensor (x along
the boresight), has ``|α| ≤ field_of_view / 2`` and ``r ≤ max_range``: the REP 117 limits the
Range messages state. Unknown field of view (NaN): no cell is in the beam.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..core.grid import Grid
from ..core.samples import SensorLimits


def in_beam_cells(grid: Grid, sensor: SensorLimits) -> NDArray[np.bool_]:
    """(cells, cells) True for the cells whose centre lies in the field of view, ``[row, col]``."""
    centres = grid.cell_centres()
    r = np.hypot(centres[..., 0], centres[..., 1])
    alpha = np.arctan2(centres[..., 1], centres[..., 0])
    if np.isnan(sensor.field_of_view):
        return np.zeros((grid.cells, grid.cells), dtype=bool)
    return (np.abs(alpha) <= sensor.field_of_view / 2.0) & (r <= sensor.max_range)
