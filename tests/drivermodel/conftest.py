"""Shared fixtures of the driver-model tests: the reference (stop-free, coastable) cycle at two rates."""

from __future__ import annotations

import pytest

from pipelines.drivermodel.cycles import DriveCycle, reference_cycle


@pytest.fixture(scope="session")
def cycle_50hz() -> DriveCycle:
    """The 240 s stand-in for the thesis's modified Millbrook cycle at the simulator's 50 Hz."""
    return reference_cycle(0.02)


@pytest.fixture(scope="session")
def cycle_10hz() -> DriveCycle:
    """The same cycle at 10 Hz, for the many-run fits (same physics, cheaper)."""
    return reference_cycle(0.1)


@pytest.fixture(scope="package", autouse=True)
def _single_threaded_blas():  # type: ignore[no-untyped-def]
    """The driver model does many small dense solves: multi-threaded BLAS only adds contention on the shared
    CI machine (measured 10–20× slower under load). Restored after this package's tests."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        yield
