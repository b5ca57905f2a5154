"""Tests for pipelines.fleet.roundabout_charts: every chart renders to a PNG from a synthetic comparison."""

from __future__ import annotations

import io

import numpy as np
import pandas as pd
import pytest
from matplotlib.image import imread

from pipelines.fleet.roundabout_charts import fuel_png, states_png, table_png, traction_png
from pipelines.fleet.roundabouts import TABLE_COLUMNS, compare_route, extract_passes, roundabout_table
from tests.fleet.geofence_synth import osm_geofences
from tests.fleet.test_roundabouts import _fleet

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def comparison_and_table():
    rng = np.random.default_rng(12)
    g = osm_geofences("liechtenstein")[0]
    cr, frames, _ = _fleet(rng, n_per_driver=4, geofence_id=g.geofence_id)
    passes = extract_passes(cr[cr.exit_gate == "B"], frames)
    return compare_route(passes, reference_driver="d1"), roundabout_table(cr, frames, [g])


def test_all_charts_are_png_images(comparison_and_table):
    cmp_, long = comparison_and_table
    for png in (states_png(cmp_), states_png(cmp_, group="B"), traction_png(cmp_), fuel_png(cmp_), table_png(long)):
        assert png.startswith(PNG)
        img = imread(io.BytesIO(png), format="png")
        assert img.shape[0] > 100 and img.shape[1] > 100


def test_empty_table_and_bad_group():
    assert table_png(pd.DataFrame(columns=list(TABLE_COLUMNS))).startswith(PNG)
    with pytest.raises(ValueError, match="group must be 'A' or 'B'"):
        states_png(None, group="C")  # type: ignore[arg-type]
