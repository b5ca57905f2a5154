"""Regenerate the README's AAP what-if table from a fleet the CLI makes, through the user's own commands (issue 19).

Run: ``.venv/bin/python scripts/whatif_table.py [--seed 14] [--days 2] [--trucks 2] [--keep DIR]``.

In a fresh SQLite database (a temporary folder, or ``--keep DIR``) it runs exactly what a user runs:
``haulwise db upgrade``; ``haulwise serve``; ``haulwise simulate-fleet --trucks N --days D --seed S --post URL``
(default fleet settings otherwise: both styles, generated roads); ``haulwise worker --once`` (the trip
pipelines); ``haulwise fit maps --truck T`` per truck; ``haulwise drivermodel fit --driver D`` per driver (on-road
fits with their verdicts); ``POST /v1/simulations`` with the eco pedal (haptic motor, braking driver) on the
drivers' own routes, ``haulwise worker --once``, ``GET /v1/simulations/{id}``; then prints the markdown table:
each driver's fitted weight and verdict, the ``fixed`` and ``adapted`` savings with their propagated intervals
and readings, and the gap to the fleet's best driver with the share each case closes.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
HW = [str(ROOT / ".venv" / "bin" / "python"), "-m", "service.cli"]
BODY = {
    "scenario": "trips",
    "frameworks": ["decentralised"],
    "duration_s": 300,
    "max_trips": 4,
    "pedal": {"target": "eco", "haptic": True},
    "brake": True,
}


def hw(args: list[str], env: dict[str, str], want_json: bool = True) -> Any:
    """Run ``haulwise ARGS`` (the CLI) and return its JSON output (or its text)."""
    p = subprocess.run([*HW, *args], env=env, cwd=ROOT, capture_output=True, text=True, check=False)
    if p.returncode not in (0, 1):
        raise SystemExit(f"haulwise {' '.join(args)} failed ({p.returncode}): {p.stderr.strip()[-2000:]}")
    return json.loads(p.stdout) if want_json else p.stdout


def _fmt(d: dict[str, Any], digits: int = 2, unit: str = " %") -> str:
    return f"{d['mean']:+.{digits}f}{unit} [{d['ci_low']:+.{digits}f}, {d['ci_high']:+.{digits}f}]"


def table(sim: dict[str, Any], fits: dict[int, dict[str, Any]], names: dict[int, str]) -> str:
    """The README table from a finished simulation (GET /v1/simulations/{id}) and the drivers' fits."""
    rows = {(x["driver_id"], x["case"]): x for x in sim["cases"]}
    gaps = {int(g["driver"]): g for g in (sim.get("gap_to_best") or {}).get("gaps", [])}
    best = (sim.get("gap_to_best") or {}).get("best")
    out = [
        "| driver | on-road q1s [95 %], verdict | fixed: fuel saving [95 %] | adapted (source): fuel saving [95 %] "
        "| gap to the fleet's best driver [95 %] | share of the gap closed (fixed / adapted) |",
        "|---|---|---|---|---|---|",
    ]
    for did in sorted(fits):
        f = fits[did]["result"]
        iv = f.get("interval") or {}
        fx, ad = rows.get((did, "fixed")), rows.get((did, "adapted"))
        g = gaps.get(did)
        gap = "—" if g is None else f"{_fmt(g['gap_l_per_100km'], 3, ' L/100 km')} ({g['gap_l_per_100km']['reading']})"
        shares = "—"
        if best is not None and str(did) == str(best):
            gap = "0 (the fleet's best driver model)"
        elif g is not None:
            sc = g["shares_closed"]
            shares = " / ".join(
                (
                    f"{v['share']:.0%} [{v['ci_low']:.0%}, {v['ci_high']:.0%}]: {v['reading']}"
                    if v.get("share") is not None
                    else v["reading"]
                )
                for k, v in sorted(sc.items(), key=lambda kv: not kv[0].startswith("fixed"))
            )
        out.append(
            f"| {names[did]} | {f['weights']['q1s']:.0f} [{iv.get('low', 0):.0f}, {iv.get('high', 0):.0f}], "
            f"{fits[did]['verdict']} | "
            + ("—" if fx is None else f"{_fmt(fx['fuel_saving_pct'])} ({fx['fuel_saving_pct']['reading']})")
            + " | "
            + (
                "—"
                if ad is None
                else f"({ad['source']}) {_fmt(ad['fuel_saving_pct'])} ({ad['fuel_saving_pct']['reading']})"
            )
            + f" | {gap} | {shares} |"
        )
    return "\n".join(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=14)
    ap.add_argument("--days", type=int, default=2)
    ap.add_argument("--trucks", type=int, default=2)
    ap.add_argument("--keep", help="use this folder for the database and archives (kept)")
    a = ap.parse_args()
    import httpx

    from pipelines.emulator.fleet import FleetConfig, build_trucks

    work = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="haulwise-whatif-"))
    work.mkdir(parents=True, exist_ok=True)
    env = {
        **os.environ,
        "HAULWISE_DATABASE_URL": f"sqlite:///{work / 'haulwise.db'}",
        "HAULWISE_ARCHIVE_DIR": str(work / "archive"),
        "HAULWISE_PIPELINE_SETTLE_S": "0",
        "OPENBLAS_NUM_THREADS": "1",
        "OMP_NUM_THREADS": "1",
    }
    hw(["db", "upgrade"], env, want_json=False)
    admin = hw(["admin", "create-token", "--role", "admin", "--name", "whatif-table", "--json"], env)["secret"]
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}"
    server = subprocess.Popen([*HW, "serve", "--port", str(port)], env=env, cwd=ROOT, stderr=subprocess.DEVNULL)
    try:
        for _ in range(200):
            try:
                if httpx.get(f"{url}/readyz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        sent = hw(
            [
                "simulate-fleet",
                *("--trucks", str(a.trucks), "--days", str(a.days), "--seed", str(a.seed)),
                *("--post", url, "--admin-token", admin, "--reliable-link", "--json"),
            ],
            env,
        )
        fleet_id = sent["fleet_id"]
        hw(["worker", "--once"], env, want_json=False)
        fleet = hw(["admin", "show-fleet", str(fleet_id), "--json"], env)
        for t in fleet["trucks"]:
            hw(["fit", "maps", "--truck", str(t["id"]), "--json"], env)
        styles = {t.driver: t.style.name for t in build_trucks(FleetConfig(trucks=a.trucks, days=a.days, seed=a.seed))}
        names = {d["id"]: f"{d['name']} ({styles.get(d['name'], '?')})" for d in fleet["drivers"]}
        fits = {d["id"]: hw(["drivermodel", "fit", "--driver", str(d["id"]), "--json"], env) for d in fleet["drivers"]}
        analyst = hw(["admin", "create-token", "--fleet", str(fleet_id), "--role", "analyst", "--json"], env)["secret"]
        h = {"Authorization": f"Bearer {analyst}"}
        sim = httpx.post(f"{url}/v1/simulations", json=BODY, headers=h, timeout=60).json()
        if "id" not in sim:
            raise SystemExit(f"POST /v1/simulations: {sim}")
        hw(["worker", "--once"], env, want_json=False)
        done = httpx.get(f"{url}/v1/simulations/{sim['id']}", headers=h, timeout=60).json()
    finally:
        server.terminate()
        server.wait(timeout=20)
    if done["status"] != "done":
        raise SystemExit(f"simulation {sim['id']} is {done['status']}: {done['jobs']}")
    print(
        f"simulate-fleet --trucks {a.trucks} --days {a.days} --seed {a.seed} (defaults otherwise); what-if "
        f"{json.dumps(BODY)}; fuel model: {done['results'][0]['cases']['fuel']['fuel_model']} "
        f"({done['results'][0]['cases']['fuel']['map_uncertainty']})\n"
    )
    print(table(done, fits, names))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
