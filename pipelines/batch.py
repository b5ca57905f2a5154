"""Parallel fan-out of per-trip work with dask.distributed (issue 4 item 11).

:func:`run_batch` maps a function over tasks on a Dask cluster — by default a ``LocalCluster`` of
``workers`` processes with one thread each (the numerics release little of the GIL, so processes
scale), or an existing cluster at ``scheduler="tcp://HOST:PORT"`` — and yields ``(task, result)``
as results complete. A failing task yields its exception instead of stopping the batch.
:func:`run_archives` runs :func:`pipelines.flows.run_trip` over archived trips and can collect
the summaries into a Parquet file.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import ExitStack
from functools import lru_cache
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")
R = TypeVar("R")


#: environment of local worker processes: numerical libraries single-threaded (trips run in parallel)
SINGLE_THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
}


class BatchError(ValueError):
    """Bad batch arguments (the message names the argument, its value and what was expected)."""


def _call(fn: Callable[[Any], Any], task: Any) -> tuple[bool, Any]:
    """Run ``fn(task)`` on a worker, returning the exception as a value so one failure never kills the batch."""
    try:
        return True, fn(task)
    except Exception as exc:  # noqa: BLE001 - reported to the caller per task
        return False, exc


def run_batch(
    tasks: Sequence[T],
    fn: Callable[[T], R],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
) -> Iterator[tuple[T, R | BaseException]]:
    """Run ``fn`` over ``tasks`` on Dask and yield ``(task, result or exception)`` as each completes.

    Parameters
    ----------
    tasks : the work items (each must be picklable, as must ``fn``)
    fn : the per-task function (e.g. a closure over :func:`pipelines.flows.run_trip`)
    workers : local worker processes (default: ``os.cpu_count()``); ignored with ``scheduler``
    scheduler : address of an existing Dask scheduler, ``"tcp://HOST:PORT"``
    progress : show a tqdm progress bar

    The local cluster is started on the first ``next()`` and closed when the iterator finishes or is
    closed. Results arrive in completion order, not task order.
    """
    if workers is not None and workers < 1:
        raise BatchError(f"workers must be >= 1, got {workers!r}")
    if scheduler is not None and not scheduler.startswith(("tcp://", "tls://", "inproc://", "ws://", "wss://")):
        raise BatchError(f"scheduler must be an address like 'tcp://HOST:PORT', got {scheduler!r}")
    items = list(tasks)
    if not items:
        return
    from distributed import Client, LocalCluster, as_completed

    with ExitStack() as stack:
        if scheduler is None:
            n = workers or os.cpu_count() or 1
            # one process per core, one BLAS thread per process: the parallelism is across trips
            cluster = stack.enter_context(
                LocalCluster(
                    n_workers=n,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=40,
                    env=SINGLE_THREAD_ENV,
                )
            )
            client = stack.enter_context(Client(cluster))
        else:
            client = stack.enter_context(Client(scheduler))
        futures = {client.submit(_call, fn, t, pure=False): i for i, t in enumerate(items)}
        bar = None
        if progress:
            from tqdm import tqdm

            bar = stack.enter_context(tqdm(total=len(items), unit="trip"))
        for fut in as_completed(futures):
            i = futures[fut]
            try:
                _, value = fut.result()
            except Exception as exc:  # noqa: BLE001 - worker death, unpicklable result …
                value = exc
            fut.release()
            if bar is not None:
                bar.update(1)
            yield items[i], value


class FixedTruck:
    """Picklable ``truck_for_path`` for :func:`run_archives` when every archive is the same truck."""

    def __init__(self, truck: Any) -> None:
        self.truck = truck

    def __call__(self, path: str) -> Any:
        return self.truck


@lru_cache(maxsize=4)
def _raster(path: str) -> Any:
    """A DEM opened once per worker process."""
    from pipelines.trip.elevation import RasterElevation

    return RasterElevation.open(path)


def _trip_task(
    path: str,
    truck_for_path: Callable[[str], Any],
    elevation: Any,
    config: Any,
    road_map: str | None = None,
    frames_dir: str | None = None,
) -> dict[str, Any]:
    from pipelines.archive import read_archive
    from pipelines.flows import TripConfig, run_trip
    from pipelines.roadmap import load_road_map

    raw = read_archive(path)
    elev = _raster(str(elevation)) if isinstance(elevation, str | Path) else elevation
    rm = load_road_map(str(road_map)) if road_map else None
    res = run_trip(raw, truck_for_path(path), elevation=elev, road_map=rm, config=config or TripConfig())
    out = res.to_dict()
    out["path"] = path
    if frames_dir is not None:
        out["frame_path"] = write_frame(res.frame, frames_dir, path)
    return out


def write_frame(frame: Any, frames_dir: str | Path, archive_path: str | Path) -> str:
    """Write a trip's 20 Hz result frame to ``frames_dir/<truck folder>/<trip>.parquet``; return the path."""
    p = Path(archive_path)
    dest = Path(frames_dir) / p.parent.name / f"{p.stem}.parquet"
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_suffix(".tmp")
    frame.to_parquet(tmp, index=False)
    tmp.replace(dest)  # never a half-written frame under the final name
    return str(dest)


class _ArchiveFn:
    """Picklable per-archive function for :func:`run_archives`."""

    def __init__(
        self,
        truck_for_path: Callable[[str], Any],
        elevation: Any,
        config: Any,
        road_map: str | None = None,
        frames_dir: str | None = None,
    ) -> None:
        self.truck_for_path, self.elevation, self.config, self.road_map = truck_for_path, elevation, config, road_map
        self.frames_dir = frames_dir

    def __call__(self, path: str) -> dict[str, Any]:
        return _trip_task(path, self.truck_for_path, self.elevation, self.config, self.road_map, self.frames_dir)


def run_archives(
    paths: Iterable[str | Path],
    truck_for_path: Callable[[str], Any],
    out_parquet: str | Path | None = None,
    *,
    elevation: Any = None,
    road_map: str | None = None,
    config: Any = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
    frames_dir: str | Path | None = None,
) -> list[dict[str, Any]]:
    """Run the trip flow over archived trips (``pipelines.archive.read_archive``) in parallel.

    Returns one record per archive: the :meth:`~pipelines.flows.TripResult.to_dict` results plus
    ``path``, or ``{"path", "error"}`` for a failed one. With ``out_parquet`` the flattened summaries
    (one row per trip) are written there: scalar summary values as columns, the others (``mass_ci_kg``,
    ``gaps``, ``missing`` …) as JSON text, and the trip's junction events as JSON text in ``junctions``.
    ``elevation`` is an elevation source or a GeoTIFF path (opened once per worker); ``road_map`` an OSM
    extract path for map-matched junctions (:func:`pipelines.roadmap.load_road_map`, read once per worker).
    With ``frames_dir`` each trip's 20 Hz frame (:mod:`pipelines.columns`) is written by its worker to
    ``frames_dir/<truck folder>/<trip>.parquet`` (:func:`write_frame`), named in the record's ``frame_path``.
    """
    fn = _ArchiveFn(truck_for_path, elevation, config, road_map, str(frames_dir) if frames_dir is not None else None)
    records: list[dict[str, Any]] = []
    for path, res in run_batch([str(p) for p in paths], fn, workers=workers, scheduler=scheduler, progress=progress):
        records.append({"path": path, "error": repr(res)} if isinstance(res, BaseException) else res)
    if out_parquet is not None:
        import pandas as pd

        rows = []
        for r in records:
            row = {"path": r["path"], "error": r.get("error")}
            for k, v in (r.get("summary") or {}).items():
                row[k] = v if isinstance(v, int | float | str | bool) or v is None else json.dumps(v)
            row["steps"] = str(r.get("steps"))
            row["junctions"] = json.dumps(r.get("junctions") or [])
            if "frame_path" in r:
                row["frame_path"] = r["frame_path"]
            rows.append(row)
        pd.DataFrame(rows).to_parquet(out_parquet, index=False)
    return records
