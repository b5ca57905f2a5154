"""Pluggable ground-elevation sources for the road gradient (thesis §2.2.3).

The thesis queried Google Maps for the land elevation at each GPS fix. Here any source that maps
WGS84 positions to elevations [m] plugs in: a GeoTIFF DEM read with rasterio (bilinear
interpolation between cell centres, e.g. the SRTM3 tile in ``pipelines.DATA_DIR / "dem"``) or any
callable. GPS altitude is *not* an elevation source: it is only a labelled fallback in
:mod:`pipelines.trip.gradient` (the thesis rules it out for its vertical inaccuracy).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from pipelines.trip import TripInputError

FloatArray = npt.NDArray[np.float64]


@runtime_checkable
class ElevationSource(Protocol):
    """Maps positions to ground elevation: ``elevation_m(lat_deg, lon_deg) -> metres`` (NaN outside)."""

    @property
    def name(self) -> str: ...

    def elevation_m(self, lat_deg: FloatArray, lon_deg: FloatArray) -> FloatArray: ...


@dataclass(frozen=True)
class CallableElevation:
    """Wraps ``fn(lat_deg, lon_deg) -> elevation [m]`` (vectorised) as an :class:`ElevationSource`."""

    fn: Callable[[FloatArray, FloatArray], npt.ArrayLike]
    name: str = "callable"

    def elevation_m(self, lat_deg: FloatArray, lon_deg: FloatArray) -> FloatArray:
        lat = np.asarray(lat_deg, dtype=np.float64)
        out = np.asarray(self.fn(lat, np.asarray(lon_deg, dtype=np.float64)), dtype=np.float64)
        if out.shape != lat.shape:
            raise TripInputError(f"elevation callable {self.name!r} returned shape {out.shape}, expected {lat.shape}")
        return out


@dataclass(frozen=True, eq=False)
class RasterElevation:
    """A DEM held in memory: ``z[row, col]`` [m] with an affine geotransform in its CRS.

    Build with :meth:`open`. Positions are transformed from WGS84 to the raster CRS with pyproj when
    it is not geographic WGS84. Sampling is bilinear between cell centres; NaN outside the raster
    or next to nodata cells.
    """

    z_m: FloatArray
    transform: tuple[float, float, float, float, float, float]  # a, b, c, d, e, f (x = a col + b row + c)
    crs_wkt: str | None = None
    name: str = "raster"

    @classmethod
    def open(cls, path: str | Path, band: int = 1) -> RasterElevation:
        """Read band ``band`` of a GeoTIFF (any rasterio-readable raster); nodata becomes NaN."""
        import rasterio

        with rasterio.open(path) as ds:
            z = ds.read(band).astype(np.float64)
            if ds.nodata is not None:
                z[z == ds.nodata] = np.nan
            t = ds.transform
            crs = ds.crs.to_wkt() if ds.crs is not None else None
        return cls(z, (t.a, t.b, t.c, t.d, t.e, t.f), crs, name=f"raster:{Path(path).name}")

    def _to_raster_xy(self, lat: FloatArray, lon: FloatArray) -> tuple[FloatArray, FloatArray]:
        if self.crs_wkt is None:
            return lon, lat
        from pyproj import CRS, Transformer

        crs = CRS.from_wkt(self.crs_wkt)
        if crs.equals(CRS.from_epsg(4326), ignore_axis_order=True):
            return lon, lat
        tr = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
        x, y = tr.transform(lon, lat)
        return np.asarray(x), np.asarray(y)

    def elevation_m(self, lat_deg: FloatArray, lon_deg: FloatArray) -> FloatArray:
        lat = np.asarray(lat_deg, dtype=np.float64)
        lon = np.asarray(lon_deg, dtype=np.float64)
        x, y = self._to_raster_xy(lat, lon)
        a, b, c, d, e, f = self.transform
        det = a * e - b * d
        # inverse affine, then shift to cell-centre coordinates
        col = (e * (x - c) - b * (y - f)) / det - 0.5
        row = (-d * (x - c) + a * (y - f)) / det - 0.5
        nr, nc = self.z_m.shape
        ok = np.isfinite(col) & np.isfinite(row) & (col >= 0) & (row >= 0) & (col <= nc - 1) & (row <= nr - 1)
        c0 = np.clip(np.floor(np.where(ok, col, 0)).astype(np.int64), 0, max(nc - 2, 0))
        r0 = np.clip(np.floor(np.where(ok, row, 0)).astype(np.int64), 0, max(nr - 2, 0))
        c1 = np.minimum(c0 + 1, nc - 1)
        r1 = np.minimum(r0 + 1, nr - 1)
        fc = np.where(ok, col, 0) - c0
        fr = np.where(ok, row, 0) - r0
        z = self.z_m
        out = (1 - fr) * ((1 - fc) * z[r0, c0] + fc * z[r0, c1]) + fr * ((1 - fc) * z[r1, c0] + fc * z[r1, c1])
        out[~ok] = np.nan
        return out


def as_elevation_source(
    src: ElevationSource | Callable[[FloatArray, FloatArray], npt.ArrayLike] | str | Path,
) -> ElevationSource:
    """Accept an :class:`ElevationSource`, an object with ``elevation_m(lat, lon)``, a raster path or a callable."""
    if isinstance(src, ElevationSource):
        return src
    if isinstance(src, str | Path):
        return RasterElevation.open(src)
    if callable(getattr(src, "elevation_m", None)):  # duck-typed source without a name
        return CallableElevation(src.elevation_m, name=type(src).__name__)  # type: ignore[attr-defined]
    if callable(src):
        return CallableElevation(src)
    raise TripInputError(f"elevation must be an ElevationSource, a raster path or a callable, got {type(src)!r}")
