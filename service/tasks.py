"""Job handlers run by the worker: job kind → function(JobContext) → JSON result."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from service.jobs import Handler, JobContext


def run_pipeline(ctx: JobContext) -> dict[str, Any]:
    """Run the trip pipeline for ``payload["trip_id"]`` and persist its results (issue 4)."""
    from service.results.service import process_trip

    return process_trip(ctx.engine, int(ctx.payload["trip_id"]), progress=ctx.progress)


def run_driver_fit(ctx: JobContext) -> dict[str, Any]:
    """Fit a driver's MPC weights (issue 8) for ``payload["fit_id"]``."""
    from service.drivermodel.service import run_fit

    return run_fit(ctx.engine, int(ctx.payload["fit_id"]), progress=ctx.progress)


def run_fit_maps(ctx: JobContext) -> dict[str, Any]:
    """Refit a truck's traction and fuel maps (issue 5)."""
    from service.maps.service import fit_truck_maps

    p = ctx.payload
    out = fit_truck_maps(
        ctx.engine, int(p["truck_id"]), from_s=p.get("from_s"), to_s=p.get("to_s"), progress=ctx.progress
    )
    return out.model_dump(mode="json")


def run_simulation_job(ctx: JobContext) -> dict[str, Any]:
    """One driver's what-if of a simulation (issue 9)."""
    from service.simulations.service import run_job

    return run_job(ctx.payload, progress=ctx.progress)


HANDLERS: dict[str, Handler] = {
    "pipeline": run_pipeline,
    "driver_fit": run_driver_fit,
    "fit_maps": run_fit_maps,
    "simulation": run_simulation_job,
}
