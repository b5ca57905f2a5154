"""Fixtures of the fault suite: a private PostgreSQL cluster per test, which the test may restart.

The fault tests restart PostgreSQL and load it hard; they run on a cluster of their own
(:mod:`tests.e2e.pgcluster`: own data directory, own port, removed afterwards), never on the machine's
shared server. Without the server binaries the tests skip, or fail when ``CI`` is set.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.e2e.pgcluster import ClusterUnavailable, PrivateCluster, private_cluster


@pytest.fixture
def private_pg(tmp_path: Path) -> Iterator[PrivateCluster]:
    """A started private PostgreSQL cluster for this test; stopped and removed afterwards (also on failure)."""
    try:
        with private_cluster(tmp_path) as cluster:
            yield cluster
    except ClusterUnavailable as exc:
        if os.environ.get("CI"):
            pytest.fail(f"PostgreSQL server binaries are required in CI: {exc}")
        pytest.skip(str(exc))
