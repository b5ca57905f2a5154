"""Typed step status and machine-readable reasons for what a pipeline step did or could not do.

Every step of the per-trip flow (:mod:`pipelines.flows`) ends in one :class:`StepStatus`: *done* (maybe
with a qualifier, e.g. "GPS curvature only"), *skipped* with a :class:`Reason` (an input is missing, so the
result is not measured), or *failed* with a reason (the step ran and broke: a plug-in raised, a fit did not
converge). The reason is a fixed code a report can act on ("not measured: no fuel signal") plus a human
sentence; nothing parses the sentence back. :meth:`StepStatus.label` is the one-line form stored as
``steps`` next to a trip's results (``"ok"``, ``"ok (…)"``, ``"skipped: …"``, ``"failed: …"``).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class StepState(StrEnum):
    """What became of a step."""

    DONE = "done"
    SKIPPED = "skipped"
    FAILED = "failed"


class Reason(StrEnum):
    """Why a result is missing, partial or assumed (stable codes for reports and clients)."""

    NO_SAMPLES = "no_samples"  # the trip has no finite samples at all
    NO_SPEED = "no_speed"  # no wheel_speed or gps_speed signal, or no valid speed sample
    NO_SIGNAL = "no_signal"  # a signal the step needs was not logged (the detail names it)
    NO_POSITION = "no_position"  # no GPS position
    NO_ELEVATION_SOURCE = "no_elevation_source"  # no DEM configured or given
    ELEVATION_SOURCE_FAILED = "elevation_source_failed"  # the DEM raised or could not be opened
    NO_ELEVATION_DATA = "no_elevation_data"  # the DEM does not cover the route
    TOO_FEW_SAMPLES = "too_few_samples"  # an estimator had too few suitable samples
    IMPLAUSIBLE_FIT = "implausible_fit"  # a fit gave a value outside its plausible bounds
    ASSUMED_VALUE = "assumed_value"  # a nominal/fallback value stands in for a measurement
    NO_SEGMENTS = "no_segments"  # no gap-free run long enough to segment
    NO_MAP = "no_map"  # no road map was available: map-based results are not used
    MAP_NOT_COVERING = "map_not_covering"  # the map does not cover the trip
    STEP_ERROR = "step_error"  # the step raised (the detail has the exception)


@dataclass(frozen=True)
class StepStatus:
    """Outcome of one pipeline step.

    Attributes
    ----------
    state : done, skipped or failed
    reason : for skipped/failed, why (a :class:`Reason`); for done, an optional qualifier code
    detail : human-readable reason (skipped/failed) or qualifier (done), may be empty for a plain done
    """

    state: StepState
    reason: Reason | None = None
    detail: str = ""

    @classmethod
    def done(cls, detail: str = "", reason: Reason | None = None) -> StepStatus:
        """A step that ran; ``detail`` qualifies a partial result (e.g. "accelerometer only")."""
        return cls(StepState.DONE, reason, detail)

    @classmethod
    def skipped(cls, reason: Reason, detail: str) -> StepStatus:
        """A step that could not run for lack of input: its results are not measured."""
        return cls(StepState.SKIPPED, reason, detail)

    @classmethod
    def failed(cls, reason: Reason, detail: str) -> StepStatus:
        """A step that ran and broke."""
        return cls(StepState.FAILED, reason, detail)

    @property
    def ok(self) -> bool:
        """True for a done step."""
        return self.state is StepState.DONE

    @property
    def label(self) -> str:
        """One-line form: ``ok``, ``ok (detail)``, ``skipped: detail`` or ``failed: detail``."""
        if self.state is StepState.DONE:
            return f"ok ({self.detail})" if self.detail else "ok"
        return f"{self.state.value}: {self.detail}"

    def to_dict(self) -> dict[str, str | None]:
        """JSON form: ``{"state", "reason", "detail"}``."""
        return {"state": self.state.value, "reason": self.reason.value if self.reason else None, "detail": self.detail}


@dataclass(frozen=True)
class Missing:
    """A result that is not measured (or only assumed), with the reason: an entry of ``summary["missing"]``."""

    reason: Reason
    detail: str

    def to_dict(self) -> dict[str, str]:
        """JSON form ``{"reason", "detail"}``."""
        return {"reason": self.reason.value, "detail": self.detail}
