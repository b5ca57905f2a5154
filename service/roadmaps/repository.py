"""All SQL for fleets' road maps."""

from __future__ import annotations

from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from service.models import FleetRoadMap


def get_map_meta(session: Session, fleet_id: int) -> tuple[str, str] | None:
    """``(name, sha256)`` of the fleet's road map, without its content, or ``None``."""
    row = session.execute(
        select(FleetRoadMap.name, FleetRoadMap.sha256).where(FleetRoadMap.fleet_id == fleet_id)
    ).first()
    return (row[0], row[1]) if row is not None else None


def get_map_content(session: Session, fleet_id: int) -> bytes | None:
    return session.scalar(select(FleetRoadMap.content).where(FleetRoadMap.fleet_id == fleet_id))


def replace_map(session: Session, fleet_id: int, name: str, sha256: str, content: bytes) -> None:
    """The fleet's map becomes this one (the caller commits)."""
    session.execute(delete(FleetRoadMap).where(FleetRoadMap.fleet_id == fleet_id))
    session.add(FleetRoadMap(fleet_id=fleet_id, name=name, sha256=sha256, n_bytes=len(content), content=content))
