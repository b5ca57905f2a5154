"""``haulwise fit maps``: fit and version a truck's traction-force and fuel-rate maps (:mod:`service.maps.service`)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from service.cli.common import mass_band, time_value


def cmd_fit_maps(args: argparse.Namespace) -> int:
    from service.admin.service import truck
    from service.cli.common import get_engine
    from service.db import session_scope
    from service.maps.service import fit_truck_maps
    from service.params import check_period, parse_time

    engine = get_engine()
    with session_scope(engine, write=False) as s:
        truck_id = truck(s, args.truck).id
    band = args.mass_band
    from_s, to_s = check_period(parse_time(args.from_, "--from"), parse_time(args.to, "--to"), "--from", "--to")
    m = fit_truck_maps(engine, truck_id, from_s=from_s, to_s=to_s, mass_band_kg=band)
    out = m.model_dump(mode="json")
    if args.json:
        print(json.dumps(out, default=str))
        return 0
    print(f"truck {truck_id}: map version {out['version']} ({out['status']}) from {out['n_trips']} trips")
    band = (out.get("fuel") or {}).get("mass_band_kg")
    if band:
        how = "--mass-band" if args.mass_band else "the busiest 200 kg band of this truck's data; --mass-band overrides"
        print(f"  fuel-map mass band: {band[0]:.0f}–{band[1]:.0f} kg ({how})")
    for name in ("traction", "fuel", "power_fuel"):
        fitted = out.get(name)
        if fitted:
            print(f"  {name}: r2={fitted.get('r2')} lag_hz={fitted.get('lag_hz')}")
        else:
            print(f"  {name}: {out['problems'].get(name)}")
    if out.get("validation"):
        print(f"  validation: {json.dumps(out['validation'], default=str)[:400]}")
    return 0 if out["status"] != "insufficient_data" else 1


def register(sub: Any) -> None:
    s = sub.add_parser("fit", help="fit vehicle models from fleet data")
    fs = s.add_subparsers(dest="fit_cmd", required=True)
    x = fs.add_parser("maps", help="fit a truck's traction-force and fuel-rate maps (eq 2.3-2.5)")
    x.add_argument("--truck", required=True)
    x.add_argument("--from", dest="from_", type=time_value, help="trips starting on or after (epoch s or ISO 8601)")
    x.add_argument("--to", type=time_value, help="trips starting before")
    x.add_argument(
        "--mass-band",
        type=mass_band,
        help="fuel-map mass band in kg, 'LO,HI' (default: the busiest 200 kg band of the truck's "
        "own data, printed; the thesis used 41800,42000, §2.2.7)",
    )
    x.add_argument("--json", action="store_true")
    x.set_defaults(func=cmd_fit_maps)
