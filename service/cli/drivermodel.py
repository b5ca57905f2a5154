"""``haulwise drivermodel simulate|fit|sweep|cycles`` and ``haulwise whatif``: the MPC driver model (Ch. 3–4).

``drivermodel …`` run the numerics of :mod:`pipelines.drivermodel` on files and shipped cycles (no
database). ``whatif`` runs an AAP what-if for a driver given as a fitted-weights JSON file, a named style
or a driver in the database (their latest fit and, with ``--scenario trips``, their recorded trips):
the request is the service's :class:`~service.simulations.schemas.SimulationSpec` and it runs through
:func:`service.simulations.service.run_spec`, as the ``simulation`` job does. Every handler returns an
exit code (0 ok, 1 a fit did not converge, 2 bad input with the reason on stderr).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

# The choices of the flags, kept here so ``--help`` imports no numerics; tests/service/test_cli.py checks
# them against pipelines.drivermodel (TaskKind, FitMethod, Framework, WEIGHT_NAMES).
TASKS = ("drive-cycle", "car-following")
FIT_METHODS = ("output-error", "prediction-error", "auto")
FRAMEWORKS = ("none", "decentralised", "decentralised-unaware", "cooperative", "one-sided")
WEIGHT_NAMES = ("q1s", "q1phi", "q1phidot", "q1d")

#: Named driver styles for local what-if runs (the thesis's fitted ranges: q1s 100–750, q1d 25–2200).
NAMED_DRIVERS: dict[str, dict[str, float]] = {
    "economical": {"q1s": 100.0, "q1d": 25.0},
    "thesis-mean": {"q1s": 380.0, "q1d": 750.0},
    "aggressive": {"q1s": 750.0, "q1d": 2200.0},
}


def _print(args: argparse.Namespace, payload: dict[str, Any], human: str) -> None:
    print(json.dumps(payload, indent=2, default=float) if getattr(args, "json", False) else human)


def _scenario(args: argparse.Namespace) -> tuple[Any, Any]:
    from pipelines.drivermodel.cycles import limit_deceleration, load_cycle, modify_cycle
    from pipelines.drivermodel.tasks import TaskKind, car_following_scenario, drive_cycle_scenario

    c = load_cycle(args.cycle)
    if args.modify:
        c = modify_cycle(c, duration_s=args.duration_s)
    elif args.duration_s:
        c = c.truncate(args.duration_s)
    if args.max_decel is not None:
        c = limit_deceleration(c, args.max_decel)
    c = c.resample(args.dt_s)
    task = TaskKind(args.task)
    sc = (
        drive_cycle_scenario(c.speed_mps, args.dt_s)
        if task is TaskKind.DRIVE_CYCLE
        else car_following_scenario(c.speed_mps, args.dt_s, args.l_thw_m + args.t_thw_s * float(c.speed_mps[0]))
    )
    return c, sc


def _options(args: argparse.Namespace) -> Any:
    from pipelines.drivermodel.tasks import Headway, SimulationOptions

    return SimulationOptions(horizon_s=args.horizon_s, headway=Headway(args.t_thw_s, args.l_thw_m), hold_s=args.hold_s)


#: ``drivermodel simulate`` without weights: the thesis drivers' mean fitted weights (issue 18): q1s = 380
#: (Table 3-4, speed-only cost) for the drive cycle, q1d = 750 (Table 3-5, distance-only) for car following.
THESIS_MEAN_WEIGHTS = {"drive-cycle": {"q1s": 380.0}, "car-following": {"q1d": 750.0}}


def _given_weights(args: argparse.Namespace) -> dict[str, float]:
    return {w: getattr(args, w) for w in WEIGHT_NAMES if getattr(args, w) is not None}


def _weights(args: argparse.Namespace) -> Any:
    """The flags' weights; none given: the thesis drivers' mean for the task (:data:`THESIS_MEAN_WEIGHTS`)."""
    from pipelines.drivermodel.tasks import DriverWeights

    return DriverWeights(**(_given_weights(args) or dict(THESIS_MEAN_WEIGHTS[args.task])))


def _weights_note(args: argparse.Namespace) -> str:
    if _given_weights(args):
        return ""
    w = ", ".join(f"{k} = {v:g}" for k, v in THESIS_MEAN_WEIGHTS[args.task].items())
    return f" [weights: the thesis drivers' mean, {w} (Tables 3-4/3-5); set --q1s/--q1d to change]"


def cmd_simulate(args: argparse.Namespace) -> int:
    """``drivermodel simulate``: one closed-loop run; RMS speed error, RMS force, RMS distance error, peak pedal."""
    from pipelines.drivermodel.tasks import simulate

    c, sc = _scenario(args)
    r = simulate(sc, _weights(args), options=_options(args))
    m = r.metrics.as_dict()
    human = (
        f"{c.name} ({args.task}, {c.duration_s:.0f} s): RMS speed error {m['rms_speed_error_mps']:.3f} m/s, "
        f"RMS pedal force {m['rms_pedal_force_n']:.2f} N, RMS distance error "
        f"{'-' if m['rms_distance_error_m'] is None else format(m['rms_distance_error_m'], '.2f')} m, "
        f"peak pedal {m['peak_pedal_rad']:.3f} rad" + _weights_note(args)
    )
    _print(args, {"cycle": c.name, "task": args.task, "weights": _weights(args).as_dict(), "metrics": m}, human)
    return 0


def cmd_fit(args: argparse.Namespace) -> int:
    """``drivermodel fit``: fit weights to a session CSV (or a database driver's trips, ``--driver``); prints the
    weights with their interval, Γ and the verdict."""
    from pipelines.drivermodel.errors import DriverModelError
    from pipelines.drivermodel.fitting import fit_chart_png, fit_driver
    from pipelines.drivermodel.sessions import read_session_csv, session_metrics
    from pipelines.drivermodel.tasks import SimulationOptions

    if getattr(args, "driver", None):
        return _fit_database_driver(args)
    if not args.session:
        raise DriverModelError("--session: give a session CSV file (or --driver D to fit a driver in the database)")
    s = read_session_csv(args.session)
    weights = tuple(w.strip() for w in args.weights.split(",")) if args.weights else None
    fit = fit_driver(s, args.task, weights, options=SimulationOptions(horizon_s=args.horizon_s), method=args.method)
    if args.chart:
        Path(args.chart).write_bytes(fit_chart_png(s, fit))
    d = fit.as_dict()
    d["session"] = s.name
    d["session_metrics"] = session_metrics(s, fit.headway).as_dict()
    fitted = ", ".join(f"{n} = {getattr(fit.weights, n):.4g}" for n in fit.fitted)
    hw = "" if fit.headway is None else f", headway {fit.headway.t_thw_s:.2f} s + {fit.headway.l_thw_m:.1f} m"
    iv = fit.interval
    span = "" if iv is None else f" [{iv.low:.3g}, {iv.high:.3g}] ({iv.identifiability})"
    reasons = "" if fit.quality is None or not fit.quality.reasons else ": " + "; ".join(fit.quality.reasons)
    human = (
        f"{s.name} ({s.task}, {fit.method} fit, hold {fit.hold_s:.2f} s): {fitted}{span} (r1 = 1){hw}, "
        f"Γ = {fit.gamma.gamma:.4f}; verdict {fit.verdict}{reasons}; "
        f"{'converged' if fit.status.converged else 'NOT converged'}: {fit.status.message}"
    )
    _print(args, d, human)
    return 0 if fit.status.converged and fit.verdict != "failed" else 1


def _fit_database_driver(args: argparse.Namespace) -> int:
    """``drivermodel fit --driver D``: the service's fit of a driver in the database on their latest closed trips
    (or ``--session-ids``), run here as the worker runs it; prints the verdict (exit 1 when failed)."""
    from service.admin.repository import driver_by_ref
    from service.cli.common import get_engine
    from service.db import session_scope
    from service.drivermodel import service as dsvc
    from service.errors import NotFound, Unprocessable
    from service.simulations import repository as sim_repo

    engine = get_engine()
    with session_scope(engine) as s:
        driver = driver_by_ref(s, args.driver, None, "--driver")
        if driver is None:
            raise NotFound(f"--driver: driver {args.driver!r} not found in the database")
        sids = [int(x) for x in args.session_ids.split(",")] if args.session_ids else None
        tids = None if sids else [t.id for t in sim_repo.latest_closed_trips(s, driver.id, args.max_trips)]
        if not sids and not tids:
            raise Unprocessable(f"--driver: driver {driver.id} has no closed trips to fit to")
        fit = dsvc.submit_fit(s, driver.id, None, session_ids=sids, trip_ids=tids, weights=None)
        driver_id = driver.id
    dsvc.run_fit(engine, fit.id)
    with session_scope(engine) as s:
        out = dsvc.get_fit(s, driver_id, fit.id, None).model_dump(mode="json")
    r = out["result"] or {}
    w = ", ".join(f"{k} = {r['weights'][k]:.4g}" for k in r.get("fitted", []))
    iv = r.get("interval") or {}
    human = (
        f"driver {driver_id} fit {fit.id} ({out['source']}): {w} [{iv.get('low', 0):.3g}, {iv.get('high', 0):.3g}], "
        f"Γ = {r.get('gamma', float('nan')):.4f}; verdict {out['verdict']}"
        + ("" if not out.get("reasons") else ": " + "; ".join(out["reasons"]))
    )
    _print(args, out, human)
    return 1 if out["verdict"] == "failed" else 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """``drivermodel sweep``: trade-off curve (RMS error vs RMS force) over one weight."""
    import numpy as np

    from pipelines.drivermodel.fitting import sweep

    _, sc = _scenario(args)
    values = (
        [float(v) for v in args.values.split(",")]
        if args.values
        else np.logspace(np.log10(args.min), np.log10(args.max), args.n).tolist()
    )
    from pipelines.drivermodel.tasks import DriverWeights

    base = DriverWeights(**_given_weights(args))  # the other weights: as given, else 0
    res = sweep(sc, args.weight, values, base, options=_options(args))
    lines = [f"{args.weight:>10} {'rms_v_err':>10} {'rms_d_err':>10} {'rms_force':>10} {'peak_pedal':>10}"]
    lines += [
        f"{v:10.4g} {e:10.3f} {d:10.3f} {f:10.3f} {p:10.3f}"
        for v, e, d, f, p in zip(
            res.values,
            res.rms_speed_error_mps,
            res.rms_distance_error_m,
            res.rms_pedal_force_n,
            res.peak_pedal_rad,
            strict=True,
        )
    ]
    _print(args, res.as_dict(), "\n".join(lines))
    return 0


def cmd_cycles(args: argparse.Namespace) -> int:
    """``drivermodel cycles``: the shipped cycles with source and licence."""
    from pipelines.drivermodel.cycles import list_cycles

    infos = list_cycles()
    _print(
        args,
        {"cycles": [i.__dict__ for i in infos]},
        "\n".join(f"{i.name:26} {i.description} — {i.source}; {i.licence}" for i in infos),
    )
    return 0


def _weights_file(path: Path) -> dict[str, float]:
    d = json.loads(path.read_text())
    w = d.get("weights", d)
    return {k: float(v) for k, v in w.items() if k in (*WEIGHT_NAMES, "r1")}


def _trip_files(files: list[str]) -> list[dict[str, Any]]:
    import numpy as np

    out = []
    for f in files:
        d = np.genfromtxt(f, delimiter=",", names=True)
        out.append({"name": Path(f).stem, "t_s": d["time_s"].tolist(), "speed_mps": d["speed_mps"].tolist()})
    return out


def _whatif_request(args: argparse.Namespace) -> dict[str, Any]:
    """The what-if spec of the flags (without the driver's weights)."""
    from pipelines.drivermodel.errors import DriverModelError

    scenarios: list[dict[str, Any]] = []
    for sc in args.scenario or ["cycle:cshvr"]:
        if sc.startswith("cycle:"):
            scenarios.append({"cycle": sc.split(":", 1)[1]})
        elif sc != "trips":
            raise DriverModelError(f"--scenario: expected cycle:NAME or trips, got {sc!r}")
    if "trips" in (args.scenario or []) and args.trip_file:
        scenarios += _trip_files(args.trip_file)
    spec: dict[str, Any] = {
        "task": args.task,
        "frameworks": [args.framework] if args.framework else ["decentralised", "one-sided"],
        "rho1": args.rho1,
        "scenarios": scenarios,
        "model": args.model,
        "cases": ["fixed", "adapted"],
    }
    if getattr(args, "allow_unreliable", False):
        spec["allow_unreliable"] = True
    if args.pedal_target != "scenario" or args.haptic:
        spec["pedal"] = {"target": args.pedal_target, "haptic": args.haptic}
        if args.eco_speed_mps is not None:
            spec["pedal"]["max_speed_mps"] = args.eco_speed_mps
        if args.eco_accel_mps2 is not None:
            spec["pedal"]["max_accel_mps2"] = args.eco_accel_mps2
    if args.brake:
        spec["brake"] = True
    if args.optimise:
        spec["optimise"] = {"limits": {}}
    return spec


def _whatif_spec(args: argparse.Namespace) -> Any:
    """The validated spec: weights from a file, a named driver, or a driver in the database."""
    from pipelines.drivermodel.errors import DriverModelError
    from service.simulations.service import driver_spec, validate_spec

    spec = _whatif_request(args)
    own_trips = "trips" in (args.scenario or []) and not args.trip_file
    if args.driver in NAMED_DRIVERS or Path(args.driver).is_file():
        if own_trips:
            raise DriverModelError(
                "--scenario trips needs --trip-file FILE (CSV time_s,speed_mps) for a local "
                "run; the service resolves a driver's trips itself"
            )
        weights = NAMED_DRIVERS.get(args.driver) or _weights_file(Path(args.driver))
        spec.pop("allow_unreliable", None)
        return validate_spec({**spec, "driver": {"weights": dict(weights)}})
    from service.db import database_exists, get_engine, session_scope
    from service.settings import get_settings

    if database_exists(get_settings().database_url):
        with session_scope(get_engine(), write=False) as s:
            from service.admin.repository import driver_by_ref

            if driver_by_ref(s, args.driver, None, "--driver") is not None:
                return driver_spec(s, args.driver, spec, own_trips=own_trips)
    raise DriverModelError(
        f"--driver: {args.driver!r} is neither a fitted-weights JSON file, a named driver "
        f"({', '.join(NAMED_DRIVERS)}) nor a driver in the database; fit the driver first (drivermodel fit --json)"
    )


def cmd_whatif(args: argparse.Namespace) -> int:
    """``whatif``: predicted fuel, time and pedal metrics with and without feedback for a driver."""
    from service.simulations.service import run_spec

    out = run_spec(_whatif_spec(args))
    _print(args, out, "\n".join(format_whatif(out)))
    return 0


def format_whatif(out: dict[str, Any]) -> list[str]:
    """Human lines of a what-if result: the per-framework differences, the fixed/adapted cases, the fuel model."""
    lines = []
    for name, diff in out["whatif"]["differences"].items():
        lines.append(
            f"{name}: fuel saving {diff['fuel_saving_pct']['mean']:+.2f} % "
            f"[{diff['fuel_saving_pct']['ci_low']:+.2f}, {diff['fuel_saving_pct']['ci_high']:+.2f}], "
            f"added time {diff['added_time_s']['mean']:+.1f} s, peak pedal "
            f"{diff['peak_pedal_change_pct']['mean']:+.1f} %, RMS feedback force "
            f"{diff['rms_feedback_force_n']['mean']:.2f} N"
        )
    if not lines:
        lines.append("no feedback framework requested: unassisted runs only")
    if "strategy" in out and out["strategy"]["best"]:
        b = out["strategy"]["best"]
        lines.append(
            f"best pedal strategy: q2s = {b['q2s']:g}, q2φ = {b['q2phi']:g}: saving {b['fuel_saving_pct']:+.2f} %"
        )
    cases = out.get("cases") or {}
    for case, cr in (cases.get("cases") or {}).items():
        for fw, d in cr["differences"].items():
            f, p = d["fuel_saving_pct"], d["peak_pedal_change_pct"]
            lines.append(
                f"{case} ({cr['source']}), {fw}: fuel saving {f['mean']:+.2f} % [{f['ci_low']:+.2f}, "
                f"{f['ci_high']:+.2f}] ({f['reading']}), peak pedal {p['mean']:+.1f} % [{p['ci_low']:+.1f}, "
                f"{p['ci_high']:+.1f}]"
            )
    if cases:
        fu = cases["fuel"]
        lines.append(
            f"fuel model: {fu['fuel_model']}; map uncertainty: {fu['map_uncertainty']}; weight draws "
            f"{cases['weight_draws']}; {cases['n_simulations']} simulations"
        )
    return lines


def _guard(fn: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """Bad input (the numerics' DriverModelError, a service error such as a spec naming a bad field): exit 2."""

    def run(args: argparse.Namespace) -> int:
        from pipelines.drivermodel.errors import DriverModelError
        from service.errors import HaulwiseError

        try:
            return int(fn(args))
        except DriverModelError as exc:
            print(f"haulwise: {exc}", file=sys.stderr)  # one line, as the CLI's error boundary prints
            return 2
        except HaulwiseError as exc:
            print(f"haulwise: {exc.message}", file=sys.stderr)
            return 2

    run.__doc__ = fn.__doc__
    return run


def _task_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--task", choices=TASKS, default="drive-cycle")
    p.add_argument("--cycle", default="cshvr", help="shipped cycle name (see 'drivermodel cycles') or a file")
    p.add_argument("--no-modify", dest="modify", action="store_false", help="do not remove stops (§3.3.1)")
    p.add_argument("--duration-s", type=float, default=240.0)
    p.add_argument("--max-decel", type=float, default=0.1, help="coastable cycle: max deceleration [m/s²]")
    p.add_argument("--dt-s", type=float, default=0.02)
    p.add_argument("--horizon-s", type=float, default=4.0)
    p.add_argument("--hold-s", type=float, default=0.0, help="intermittent control update interval [s]")
    p.add_argument("--t-thw-s", type=float, default=2.0)
    p.add_argument("--l-thw-m", type=float, default=5.0)
    for w in WEIGHT_NAMES:
        p.add_argument(
            f"--{w}",
            type=float,
            default=None,
            help="driver weight (r1 = 1); simulate without any weight: the thesis drivers' mean, q1s = 380 (drive "
            "cycle, Table 3-4) or q1d = 750 (car following, Table 3-5); sweep: 0"
            if w in ("q1s", "q1d")
            else "driver weight (default 0)",
        )
    p.add_argument("--json", action="store_true")


def register(subparsers: Any) -> None:
    """Add ``drivermodel {simulate,fit,sweep,cycles}`` and ``whatif``."""
    dm = subparsers.add_parser("drivermodel", help="MPC driver model (thesis Chapter 3)")
    sub = dm.add_subparsers(dest="drivermodel_command", required=True)

    p = sub.add_parser("simulate", help="closed-loop run on a cycle")
    _task_args(p)
    p.set_defaults(func=_guard(cmd_simulate))

    p = sub.add_parser("fit", help="fit driver weights to a session CSV (or a database driver's trips)")
    p.add_argument("--session", help="session CSV file")
    p.add_argument("--driver", help="a driver in the database (id or name): fit on their trips (or --session-ids)")
    p.add_argument("--session-ids", help="with --driver: comma-separated simulator session ids instead of trips")
    p.add_argument("--max-trips", type=int, default=30, help="with --driver: their latest N closed trips")
    p.add_argument("--task", choices=TASKS, default=None)
    p.add_argument("--weights", default=None, help="comma-separated weights to fit (default q1s or q1d)")
    p.add_argument(
        "--method",
        choices=FIT_METHODS,
        default="auto",
        help="output-error (minimise Γ, the thesis) or prediction-error (the force predicted from the "
        "recorded state); auto: prediction error when the session records the force",
    )
    p.add_argument("--horizon-s", type=float, default=4.0)
    p.add_argument("--chart", default=None, help="write measured-vs-model PNG here")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_guard(cmd_fit))

    p = sub.add_parser("sweep", help="trade-off sweep of one weight")
    _task_args(p)
    p.add_argument("--weight", choices=WEIGHT_NAMES, default="q1s")
    p.add_argument("--values", default=None, help="comma-separated values (else --min/--max/--n log-spaced)")
    p.add_argument("--min", type=float, default=0.5)
    p.add_argument("--max", type=float, default=1000.0)
    p.add_argument("--n", type=int, default=9)
    p.set_defaults(func=_guard(cmd_sweep))

    p = sub.add_parser("cycles", help="list the shipped drive cycles")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_guard(cmd_cycles))

    w = subparsers.add_parser("whatif", help="AAP what-if for a driver (weights file, named style or database driver)")
    w.add_argument(
        "--driver",
        required=True,
        help=f"fitted-weights JSON file, a named driver ({', '.join(NAMED_DRIVERS)}) or a driver in the database "
        "(id or name: latest fit, recorded trips)",
    )
    w.add_argument("--framework", choices=FRAMEWORKS, default=None)
    w.add_argument("--rho1", type=float, default=0.75)
    w.add_argument("--task", choices=TASKS, default="drive-cycle")
    w.add_argument("--scenario", action="append", help="cycle:NAME or trips (repeatable)")
    w.add_argument("--trip-file", action="append", help="CSV time_s,speed_mps for --scenario trips")
    w.add_argument("--model", choices=["linear", "nonlinear"], default="linear")
    w.add_argument(
        "--pedal-target",
        choices=["scenario", "eco"],
        default="scenario",
        help="the controller's speed reference: the driver's own (thesis) or an eco target",
    )
    w.add_argument("--eco-speed-mps", type=float, default=None, help="eco target's speed cap [m/s] (default 22.2)")
    w.add_argument("--eco-accel-mps2", type=float, default=None, help="eco target's acceleration limit [m/s²]")
    w.add_argument("--haptic", action="store_true", help="the motor cannot press a released pedal")
    w.add_argument("--brake", action="store_true", help="the simulated driver brakes to their target")
    w.add_argument("--optimise", action="store_true", help="also search the pedal strategy (§5.2.5)")
    w.add_argument("--allow-unreliable", action="store_true", help="simulate a database driver whose fit is failed")
    w.add_argument("--json", action="store_true")
    w.set_defaults(func=_guard(cmd_whatif))
