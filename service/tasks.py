"""Job handlers run by the worker: job kind → function(JobContext) → JSON result."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from service.worker import JobContext


def run_pipeline(ctx: JobContext) -> dict[str, Any]:
    """Run the trip pipeline for ``payload["trip_id"]`` and persist its results (issue 4)."""
    from service.results.service import process_trip

    return process_trip(ctx.engine, int(ctx.payload["trip_id"]), progress=ctx.progress)


HANDLERS = {"pipeline": run_pipeline}
