"""Which OSM extract a fleet's trips are matched to, and where osmium can read it.

A fleet that imported an extract (``haulwise geofences import-osm FILE``) has it stored whole in
``fleet_road_maps``; its trips are map-matched to it (junctions by the graph, issue 16; OSM ``maxspeed``
for overspeed, issue 15) and its trip pages draw its roads when tiles are off. A fleet without one uses the
deployment's ``HAULWISE_OSM_PATH``, if set. Workers and API replicas on other machines read the stored bytes
and write them once to a content-addressed file (``<temp>/haulwise-road-maps/<sha256>/<name>``), which
:func:`pipelines.roadmap.load_road_map` then caches per path.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

from sqlalchemy.orm import Session

from service.roadmaps import repository as repo

#: the stored extract is at most this large [bytes] (a city or a small country; Liechtenstein is 1.3 MB)
MAX_MAP_BYTES = 64 * 1024 * 1024


def cache_dir() -> Path:
    return Path(os.environ.get("HAULWISE_ROAD_MAP_CACHE") or Path(tempfile.gettempdir()) / "haulwise-road-maps")


def store_fleet_map(session: Session, fleet_id: int, path: str) -> str | None:
    """Keep the extract at ``path`` as the fleet's road map (replacing an earlier one; the caller commits).

    Returns its name, or ``None`` when the file is larger than :data:`MAX_MAP_BYTES` (not stored: the
    fleet keeps its earlier map or the deployment's)."""
    p = Path(path)
    if p.stat().st_size > MAX_MAP_BYTES:
        return None
    content = p.read_bytes()
    repo.replace_map(session, fleet_id, p.name, hashlib.sha256(content).hexdigest(), content)
    return p.name


def fleet_map_path(session: Session, fleet_id: int) -> str | None:
    """A readable file holding the fleet's stored road map, or ``None`` when it has none."""
    meta = repo.get_map_meta(session, fleet_id)
    if meta is None:
        return None
    name, sha = meta
    target = cache_dir() / sha / Path(name).name
    if not target.is_file():
        content = repo.get_map_content(session, fleet_id)
        if content is None:  # deleted meanwhile
            return None
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=".part-", suffix=target.name)
        with os.fdopen(fd, "wb") as f:
            f.write(content)
        os.replace(tmp, target)  # atomic: a concurrent reader sees the whole file or none
    return str(target)


def road_map_path(session: Session, fleet_id: int, deployment_osm_path: str | None) -> str | None:
    """The extract for the fleet's trips: the fleet's own, else the deployment's ``HAULWISE_OSM_PATH``."""
    return fleet_map_path(session, fleet_id) or deployment_osm_path
