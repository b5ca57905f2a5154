"""``haulwise admin …``: fleets, trucks, drivers, devices and tokens (:mod:`service.admin.service`)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from service.cli.common import db_id, positive_float, time_value
from service.cli.output import emit

ROLES = ("manager", "analyst", "admin")  # service.models.Role (tests/service/test_cli.py checks)


def _run(a: argparse.Namespace) -> Any:
    from service.admin import service as svc
    from service.cli.common import get_engine
    from service.db import session_scope
    from service.params import parse_time

    with session_scope(get_engine()) as session:
        match a.admin_cmd:
            case "create-fleet":
                return svc.create_fleet(session, a.name, a.time_zone)
            case "set-time-zone":
                return svc.set_fleet_time_zone(session, a.fleet, None if a.time_zone in ("", "-") else a.time_zone)
            case "create-truck":
                return svc.create_truck(session, a.fleet, a.registration, json.loads(a.spec) if a.spec else None)
            case "create-driver":
                return svc.create_driver(session, a.fleet, a.name, a.card_id)
            case "assign-driver":
                return svc.assign_driver(session, a.truck, a.driver, parse_time(a.from_, "--from"))
            case "create-device":
                return svc.create_device(session, a.truck)
            case "create-token":
                return svc.create_token(session, a.fleet, a.role, a.name or "")
            case "revoke-token":
                return svc.revoke_token(session, a.token_id)
            case "revoke-device":
                return svc.revoke_device(session, a.device_id)
            case "set-mass":
                return svc.set_weighbridge_mass(session, a.trip_id, a.mass_kg)
            case "show-fleet":
                return svc.show_fleet(session, a.fleet)
    raise AssertionError(a.admin_cmd)


def cmd_admin(args: argparse.Namespace) -> int:
    out = _run(args).model_dump(mode="json")
    human = None
    if "secret" in out:
        human = "\n".join(f"{k}: {v}" for k, v in out.items() if k != "secret")
        human += f"\nsecret (shown once, store it now): {out['secret']}"
    emit(out, args.json, human)
    return 0


def register(sub: Any) -> None:
    s = sub.add_parser("admin", help="create fleets, trucks, drivers, devices and tokens")
    adm = s.add_subparsers(dest="admin_cmd", required=True)

    def a(name: str, help_: str) -> argparse.ArgumentParser:
        x: argparse.ArgumentParser = adm.add_parser(name, help=help_)
        x.add_argument("--json", action="store_true", help="machine-readable output")
        return x

    x = a("create-fleet", "create a fleet")
    x.add_argument("name")
    x.add_argument("--time-zone", help="IANA time zone (default: HAULWISE_TRIP_TIMEZONE)")
    x = a("set-time-zone", "set a fleet's time zone (trip codes, trip page times, report labels)")
    x.add_argument("fleet", help="fleet id or name")
    x.add_argument("time_zone", help="IANA time zone, e.g. Europe/London; '-' = the setting")
    x = a("create-truck", "create a truck")
    x.add_argument("--fleet", required=True)
    x.add_argument("--registration", required=True)
    x.add_argument("--spec", help="JSON object of TruckSpec overrides")
    x = a("create-driver", "create a driver")
    x.add_argument("--fleet", required=True)
    x.add_argument("--name", required=True)
    x.add_argument("--card-id")
    x = a("assign-driver", "assign a driver to a truck from a time on")
    x.add_argument("--truck", required=True)
    x.add_argument("--driver", required=True)
    x.add_argument("--from", dest="from_", type=time_value, help="epoch s or ISO 8601 (default now)")
    a("create-device", "register a logger; prints its key once").add_argument("--truck", required=True)
    x = a("create-token", "create a user token; prints it once")
    x.add_argument("--fleet", help="fleet id or name (omit for a global admin)")
    x.add_argument("--role", required=True, choices=ROLES)
    x.add_argument("--name")
    a("revoke-token", "revoke a user token").add_argument("token_id", type=db_id)
    a("revoke-device", "revoke a device key").add_argument("device_id", type=db_id)
    x = a("set-mass", "record a trip's weighbridge mass")
    x.add_argument("trip_id", type=db_id)
    x.add_argument("mass_kg", type=positive_float)
    a("show-fleet", "show a fleet's trucks and drivers").add_argument("fleet")
    s.set_defaults(func=cmd_admin)
