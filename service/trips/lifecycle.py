"""Trip lifecycle: which trip every stored sample belongs to, as a pure function of the truck's timeline.

Rules (thesis §2.1.2, issues 2 and 17):

* the truck's timeline is the union of every packet's samples, CAN frames and ignition events;
* an ignition-on at ``t`` starts a trip at ``t`` (samples at or after ``t`` belong to it), an
  ignition-off at ``t`` ends the trip it falls in at ``t`` (samples at ``t`` still belong to it);
* between one ignition-on and the next ignition-off with no other event between (one ignition
  cycle) everything is one trip, however long the logger was silent inside it;
* everywhere else (no ignition seen, or an ignition-on whose ignition-off never arrived) a silence
  longer than ``idle_gap_s`` ends a trip and the next data starts a new one;
* trip codes ``YYYY.MM.DD-t`` count per truck per day in start order (renumbered when trips change);
* the driver is the one assigned to the truck at the trip's start (or the CAN driver card seen).

Because the trips are a function of the *set* of packets, they do not depend on arrival order: a late
packet joins the trip whose span it falls in, and late events move samples between trips, split trips
and merge them (``service.ingest.service`` re-plans the affected window on every such packet).

The functions here are pure: they see stored rows only as :class:`Span` intervals. A *cut* is a
boundary ``b`` such that a time ``x`` lies right of it iff ``x >= b``: an ignition-on at ``t`` cuts at
``t``, an ignition-off at ``t`` at the next float after ``t``. A stored row never straddles a cut
(:func:`straddling_cuts` finds the rows that must be split first) and never holds a silence longer
than the idle gap that no other row fills (rows are cut at a packet's own silences when written,
:func:`packet_bounds`), so treating rows as intervals gives the same trips as treating every sample.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Hashable, Iterable, Sequence
from dataclasses import dataclass
from zoneinfo import ZoneInfo

import numpy as np
import numpy.typing as npt


@dataclass(frozen=True, order=True)
class Ignition:
    """An ignition event: ``on`` at ``t_s`` [epoch s]."""

    t_s: float
    on: bool

    @property
    def cut_s(self) -> float:
        """The cut's boundary: ``x`` lies right of the cut iff ``x >= cut_s``."""
        return self.t_s if self.on else float(np.nextafter(self.t_s, np.inf))


@dataclass(frozen=True)
class Span:
    """A stored (or about to be stored) row of the truck's timeline: its first and last time [epoch s].

    ``key`` identifies the row for the caller; ``n_samples`` and ``packet_id`` are carried through to
    the trip totals.
    """

    key: Hashable
    t_first_s: float
    t_last_s: float
    n_samples: int = 0
    packet_id: int | None = None


@dataclass(frozen=True)
class TripPlan:
    """One trip of the plan: its extent, its ignition events and the keys of its rows."""

    first_s: float  # first point of the timeline in the trip (ignition-on time if it started with one)
    last_s: float  # last point (ignition-off time if it ended with one)
    ignition_on_s: float | None
    ignition_off_s: float | None
    members: tuple[Hashable, ...]
    n_samples: int
    packet_ids: frozenset[int]


def unique_events(events: Iterable[Ignition]) -> list[Ignition]:
    """The distinct events in cut order (an ignition-on sorts before an ignition-off at the same time)."""
    return sorted(set(events), key=lambda e: (e.cut_s, not e.on))


def straddling_cuts(span: Span, events: Sequence[Ignition]) -> list[Ignition]:
    """The events whose cut falls strictly inside ``span`` (its row must be split at them)."""
    return [e for e in events if span.t_first_s < e.cut_s <= span.t_last_s]


def packet_bounds(times_s: npt.NDArray[np.float64], events: Iterable[Ignition], idle_gap_s: float) -> np.ndarray:
    """Where one packet's rows are cut: at every event's cut and inside every silence > ``idle_gap_s``.

    ``times_s`` are all of the packet's times (samples, frames, its own event times; any order).
    Returns sorted boundaries; the piece of a time ``x`` is ``np.searchsorted(bounds, x, "right")``.
    """
    t = np.sort(np.asarray(times_s, dtype=np.float64))
    gaps = t[1:][np.diff(t) > idle_gap_s] if t.size > 1 else np.empty(0)
    cuts = np.array([e.cut_s for e in events], dtype=np.float64)
    return np.unique(np.concatenate([gaps, cuts]))


def plan_trips(spans: Sequence[Span], events: Iterable[Ignition], idle_gap_s: float) -> list[TripPlan]:
    """The trips of a stretch of a truck's timeline (pure; see the module docstring for the rules).

    ``spans`` must not straddle any cut of ``events`` (raises ``ValueError`` naming the row).
    Trips come back in time order; every span and every event belongs to exactly one trip.
    """
    evs = unique_events(events)
    bounds = np.array([e.cut_s for e in evs], dtype=np.float64)
    n_seg = len(evs) + 1
    members: list[list[tuple[float, float, Span | Ignition]]] = [[] for _ in range(n_seg)]
    for sp in spans:
        k0 = int(np.searchsorted(bounds, sp.t_first_s, "right"))
        k1 = int(np.searchsorted(bounds, sp.t_last_s, "right"))
        if k0 != k1:
            raise ValueError(f"row {sp.key!r} [{sp.t_first_s!r}, {sp.t_last_s!r}] straddles an ignition cut")
        members[k0].append((sp.t_first_s, sp.t_last_s, sp))
    for ev in evs:
        k = int(np.searchsorted(bounds, ev.t_s, "right"))
        members[k].append((ev.t_s, ev.t_s, ev))
    plans: list[TripPlan] = []
    for k, items in enumerate(members):
        if not items:
            continue
        items.sort(key=lambda x: (x[0], x[1]))
        cycle = 0 < k < n_seg - 1 and evs[k - 1].on and not evs[k].on
        group: list[tuple[float, float, Span | Ignition]] = []
        reach = -np.inf
        for item in items:
            if group and not cycle and item[0] > reach + idle_gap_s:
                plans.append(_plan(group))
                group, reach = [], -np.inf
            group.append(item)
            reach = max(reach, item[1])
        plans.append(_plan(group))
    return plans


def _plan(group: list[tuple[float, float, Span | Ignition]]) -> TripPlan:
    spans = [x[2] for x in group if isinstance(x[2], Span)]
    evs = [x[2] for x in group if isinstance(x[2], Ignition)]
    on = [e.t_s for e in evs if e.on]
    off = [e.t_s for e in evs if not e.on]
    return TripPlan(
        first_s=min(x[0] for x in group),
        last_s=max(x[1] for x in group),
        ignition_on_s=on[0] if on else None,
        ignition_off_s=off[-1] if off else None,
        members=tuple(s.key for s in spans),
        n_samples=sum(s.n_samples for s in spans),
        packet_ids=frozenset(s.packet_id for s in spans if s.packet_id is not None),
    )


def trip_day(t_s: float, tz: str) -> str:
    """The trip's day ``YYYY-MM-DD`` in time zone ``tz`` (trip codes count per truck per day)."""
    return dt.datetime.fromtimestamp(t_s, ZoneInfo(tz)).date().isoformat()


def day_codes(day: str, n: int) -> list[str]:
    """The codes ``YYYY.MM.DD-1 … -n`` of a truck's ``n`` trips of ``day`` in start order."""
    prefix = day.replace("-", ".")
    return [f"{prefix}-{k}" for k in range(1, n + 1)]
