"""Ground-elevation sources (§2.2.3): GeoTIFF via rasterio (bilinear oracle on a plane), callables, the SRTM tile."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipelines import DATA_DIR
from pipelines.trip import TripInputError
from pipelines.trip.elevation import CallableElevation, ElevationSource, RasterElevation, as_elevation_source


def _write_plane(path: Path, a: float, b: float, c: float) -> tuple[float, float, float]:
    """A GeoTIFF (EPSG:4326, 0.001° cells) of z = a + b·lon + c·lat sampled at cell centres."""
    import rasterio
    from affine import Affine

    lon0, lat0, d = 10.0, 50.2, 0.001
    rows, cols = 200, 300
    lon_c = lon0 + (np.arange(cols) + 0.5) * d
    lat_c = lat0 - (np.arange(rows) + 0.5) * d
    z = a + b * lon_c[None, :] + c * lat_c[:, None]
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        height=rows,
        width=cols,
        count=1,
        dtype="float64",
        crs="EPSG:4326",
        transform=Affine(d, 0.0, lon0, 0.0, -d, lat0),
        nodata=-9999.0,
    ) as ds:
        ds.write(z, 1)
    return lon0, lat0, d


def test_raster_bilinear_is_exact_on_a_plane(tmp_path: Path) -> None:
    a, b, c = 100.0, 2000.0, -3000.0
    p = tmp_path / "plane.tif"
    lon0, lat0, d = _write_plane(p, a, b, c)
    src = as_elevation_source(p)
    assert isinstance(src, RasterElevation) and isinstance(src, ElevationSource)
    rng = np.random.default_rng(0)
    lon = rng.uniform(lon0 + d, lon0 + 299 * d, 500)
    lat = rng.uniform(lat0 - 199 * d, lat0 - d, 500)
    np.testing.assert_allclose(src.elevation_m(lat, lon), a + b * lon + c * lat, rtol=1e-12)
    out = src.elevation_m(np.array([lat0 + 1.0, np.nan]), np.array([lon0, lon0]))
    assert np.isnan(out).all()


def test_srtm_tile_of_monaco_gives_plausible_heights() -> None:
    src = RasterElevation.open(DATA_DIR / "dem" / "monaco_srtm3.tif")
    h = src.elevation_m(np.array([43.7384, 43.7310]), np.array([7.4246, 7.4190]))
    assert np.all(np.isfinite(h)) and np.all((h > -10) & (h < 600))


def test_callable_source_and_shape_check() -> None:
    src = as_elevation_source(lambda lat, lon: lat * 0 + 7.0)
    assert src.elevation_m(np.zeros(3), np.zeros(3)).tolist() == [7.0] * 3
    bad = CallableElevation(lambda lat, lon: np.zeros(2), name="bad")
    with pytest.raises(TripInputError, match="bad"):
        bad.elevation_m(np.zeros(3), np.zeros(3))
    with pytest.raises(TripInputError):
        as_elevation_source(3)  # type: ignore[arg-type]
