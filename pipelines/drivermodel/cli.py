"""CLI of the driver model: ``haulwise drivermodel simulate|fit|sweep|cycles`` and ``haulwise whatif``.

:func:`register` adds the parsers to the service CLI's subparsers; every handler takes the parsed
``argparse.Namespace`` and returns an exit code (0 ok, 2 bad input), printing human output or JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.drivermodel.aap import Framework
from pipelines.drivermodel.cycles import limit_deceleration, list_cycles, load_cycle, modify_cycle
from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.fitting import FitMethod, fit_chart_png, fit_driver, sweep
from pipelines.drivermodel.sessions import read_session_csv, session_metrics
from pipelines.drivermodel.tasks import (
    WEIGHT_NAMES,
    DriverWeights,
    Headway,
    SimulationOptions,
    TaskKind,
    car_following_scenario,
    drive_cycle_scenario,
    simulate,
)
from pipelines.drivermodel.whatif import run_simulation

#: Named driver styles for local what-if runs (the thesis's fitted ranges: q1s 100–750, q1d 25–2200).
NAMED_DRIVERS: dict[str, dict[str, float]] = {
    "economical": {"q1s": 100.0, "q1d": 25.0},
    "thesis-mean": {"q1s": 380.0, "q1d": 750.0},
    "aggressive": {"q1s": 750.0, "q1d": 2200.0},
}


def _print(args: argparse.Namespace, payload: dict[str, Any], human: str) -> None:
    print(json.dumps(payload, indent=2, default=float) if getattr(args, "json", False) else human)


def _scenario(args: argparse.Namespace):  # type: ignore[no-untyped-def]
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


def _options(args: argparse.Namespace) -> SimulationOptions:
    return SimulationOptions(horizon_s=args.horizon_s, headway=Headway(args.t_thw_s, args.l_thw_m), hold_s=args.hold_s)


#: ``drivermodel simulate`` / ``sweep`` without weights: the thesis drivers' mean fitted weights (issue 18):
#: q1s = 380 (Table 3-4, speed-only cost) for the drive cycle, q1d = 750 (Table 3-5, distance-only) for car following.
THESIS_MEAN_WEIGHTS = {"drive-cycle": {"q1s": 380.0}, "car-following": {"q1d": 750.0}}


def _weights(args: argparse.Namespace) -> DriverWeights:
    given = {w: getattr(args, w) for w in WEIGHT_NAMES if getattr(args, w) is not None}
    if not given:
        given = dict(THESIS_MEAN_WEIGHTS[args.task])
    return DriverWeights(**given)


def _weights_note(args: argparse.Namespace) -> str:
    if any(getattr(args, w) is not None for w in WEIGHT_NAMES):
        return ""
    w = ", ".join(f"{k} = {v:g}" for k, v in THESIS_MEAN_WEIGHTS[args.task].items())
    return f" [weights: the thesis drivers' mean, {w} (Tables 3-4/3-5); set --q1s/--q1d to change]"


def cmd_simulate(args: argparse.Namespace) -> int:
    """``drivermodel simulate``: one closed-loop run; RMS speed error, RMS force, RMS distance error, peak pedal."""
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
    """``drivermodel fit``: fit weights to a session CSV; prints weights, their interval, Γ and the verdict."""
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


def cmd_sweep(args: argparse.Namespace) -> int:
    """``drivermodel sweep``: trade-off curve (RMS error vs RMS force) over one weight."""
    _, sc = _scenario(args)
    values = (
        [float(v) for v in args.values.split(",")]
        if args.values
        else np.logspace(np.log10(args.min), np.log10(args.max), args.n).tolist()
    )
    base = DriverWeights(**{w: getattr(args, w) for w in WEIGHT_NAMES if getattr(args, w) is not None})
    res = sweep(sc, args.weight, values, base, options=_options(args))  # other weights: as given, else 0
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
    infos = list_cycles()
    _print(
        args,
        {"cycles": [i.__dict__ for i in infos]},
        "\n".join(f"{i.name:26} {i.description} — {i.source}; {i.licence}" for i in infos),
    )
    return 0


def _driver_weights(spec: str) -> dict[str, float]:
    if spec in NAMED_DRIVERS:
        return dict(NAMED_DRIVERS[spec])
    p = Path(spec)
    if not p.is_file():
        raise DriverModelError(
            f"--driver: {spec!r} is neither a fitted-weights JSON file nor a named driver "
            f"({', '.join(NAMED_DRIVERS)}); fit the driver first (drivermodel fit --json)"
        )
    d = json.loads(p.read_text())
    w = d.get("weights", d)
    return {k: float(v) for k, v in w.items() if k in (*WEIGHT_NAMES, "r1")}


def cmd_whatif(args: argparse.Namespace) -> int:
    """``whatif``: predicted fuel, time and pedal metrics with and without feedback for a driver (local run)."""
    scenarios: list[dict[str, Any]] = []
    for sc in args.scenario or ["cycle:cshvr"]:
        if sc.startswith("cycle:"):
            scenarios.append({"cycle": sc.split(":", 1)[1]})
        elif sc == "trips":
            if not args.trip_file:
                raise DriverModelError(
                    "--scenario trips needs --trip-file FILE (CSV time_s,speed_mps) for a local "
                    "run; the service resolves a driver's trips itself"
                )
            for f in args.trip_file:
                d = np.genfromtxt(f, delimiter=",", names=True)
                scenarios.append(
                    {"name": Path(f).stem, "t_s": d["time_s"].tolist(), "speed_mps": d["speed_mps"].tolist()}
                )
        else:
            raise DriverModelError(f"--scenario: expected cycle:NAME or trips, got {sc!r}")
    fw = [args.framework] if args.framework else ["decentralised", "one-sided"]
    spec: dict[str, Any] = {
        "driver": {"weights": _driver_weights(args.driver)},
        "task": args.task,
        "frameworks": fw,
        "rho1": args.rho1,
        "scenarios": scenarios,
        "model": args.model,
        "cases": ["fixed", "adapted"],
    }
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
    out = run_simulation(spec)
    _print(args, out, "\n".join(format_whatif(out)))
    return 0


def format_whatif(out: dict[str, Any]) -> list[str]:
    """Human lines of a what-if result: the old per-framework differences, the fixed/adapted cases, the fuel model."""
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
            f = d["fuel_saving_pct"]
            p = d["peak_pedal_change_pct"]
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


def _guard(fn):  # type: ignore[no-untyped-def]
    def run(args: argparse.Namespace) -> int:
        try:
            return int(fn(args))
        except DriverModelError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2

    run.__doc__ = fn.__doc__
    return run


def _task_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--task", choices=[t.value for t in TaskKind], default=TaskKind.DRIVE_CYCLE.value)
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
            help="driver weight (r1 = 1); none given: the thesis drivers' mean, q1s = 380 (drive cycle, Table "
            "3-4) or q1d = 750 (car following, Table 3-5)"
            if w in ("q1s", "q1d")
            else "driver weight (default 0)",
        )
    p.add_argument("--json", action="store_true")


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``drivermodel {simulate,fit,sweep,cycles}`` and ``whatif`` to the service CLI."""
    dm = subparsers.add_parser("drivermodel", help="MPC driver model (thesis Chapter 3)")
    sub = dm.add_subparsers(dest="drivermodel_command", required=True)

    p = sub.add_parser("simulate", help="closed-loop run on a cycle")
    _task_args(p)
    p.set_defaults(func=_guard(cmd_simulate))

    p = sub.add_parser("fit", help="fit driver weights to a session CSV (or, with a database, a driver's trips)")
    p.add_argument("--session", help="session CSV file")
    p.add_argument("--task", choices=[t.value for t in TaskKind], default=None)
    p.add_argument("--weights", default=None, help="comma-separated weights to fit (default q1s or q1d)")
    p.add_argument(
        "--method",
        choices=[m.value for m in FitMethod],
        default=FitMethod.AUTO.value,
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

    w = subparsers.add_parser("whatif", help="AAP what-if for a driver (local run)")
    w.add_argument(
        "--driver", required=True, help=f"fitted-weights JSON file or a named driver ({', '.join(NAMED_DRIVERS)})"
    )
    w.add_argument("--framework", choices=[f.value for f in Framework], default=None)
    w.add_argument("--rho1", type=float, default=0.75)
    w.add_argument("--task", choices=[t.value for t in TaskKind], default=TaskKind.DRIVE_CYCLE.value)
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
    w.add_argument("--json", action="store_true")
    w.set_defaults(func=_guard(cmd_whatif))


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (``python -m pipelines.drivermodel.cli …``) for local use and tests."""
    parser = argparse.ArgumentParser(prog="haulwise")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
