"""Issue-19 item 2: on-road fits from a truck's own trips (the pipeline's 20 Hz frame), and why the old one failed.

The emulated fleets are default ``simulate-fleet`` fleets (FleetConfig defaults: 2 trucks, both styles) run
through the trip pipeline as a user's trips are. Tuning: the stretch selection, the rotating-mass and
gear-change corrections, MIN_STRETCH_S and MAX_BALANCE_RATIO were set on seeds 11, 5, 14 and 21 (2 days);
checked here on seeds 27 and 40 and, for the issue's own fleet, seed 11 (the failure it reports).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipelines import columns as C
from pipelines.drivermodel.fitting import fit_on_road
from pipelines.drivermodel.onroad import (
    MAX_BALANCE_RATIO,
    OnRoadModel,
    driver_stretches,
    fit_on_road_stretches,
    on_road_model,
    thesis_traction_n_per_rad,
)
from pipelines.drivermodel.vehicle import VehiclePedalModel
from pipelines.truck import DAF_CF85


def _frame(n: int = 4000, dt: float = 0.05) -> pd.DataFrame:
    t = 1.5e9 + dt * np.arange(n)
    v = 15.0 + 2.0 * np.sin(np.arange(n) * dt / 20.0)
    return pd.DataFrame(
        {
            C.T_S: t,
            C.VALID: True,
            C.BRAKE: False,
            C.CRUISE: False,
            C.GEAR: 11,
            C.SPEED_MPS: v,
            C.ACCEL_MPS2: np.gradient(v, t),
            C.STATE_B: "accelerator",
            C.ENGINE_TORQUE_PCT: 30.0,
            C.MASS_KG: 40000.0,
            C.GRADE_RAD: 0.0,
            C.GEAR_CHANGE: False,
        }
    )


def test_stretches_are_where_the_driver_works_the_pedal() -> None:
    fr = _frame()
    fr.loc[1000:1500, C.CRUISE] = True  # 25 s of cruise control
    fr.loc[3000:3050, C.BRAKE] = True
    st = driver_stretches(fr, DAF_CF85, "trip")
    assert [round(s.duration_s) for s in st] == [50, 75, 47]  # 0–50, 75–150 and 152.6–200 s; cruise and brake cut
    fr2 = _frame()
    fr2.loc[:, C.STATE_B] = "cruise"
    assert driver_stretches(fr2, DAF_CF85, "trip") == []
    with pytest.raises(Exception, match="lacks column"):
        driver_stretches(fr.drop(columns=[C.ENGINE_TORQUE_PCT]), DAF_CF85)


def test_on_road_model_has_the_thesis_pedal_scale() -> None:
    """One radian of the thesis-equivalent pedal gives this truck the acceleration it gives the Chapter 3 truck."""
    m = on_road_model(DAF_CF85, 40000.0)
    assert m.traction_n_per_rad / m.mass_kg == pytest.approx(thesis_traction_n_per_rad() / 36600.0)
    assert OnRoadModel.from_dict(m.as_dict()) == m


def _fleet_stretches(
    seed: int, days: int
) -> tuple[dict[str, list], dict[str, list], dict[str, tuple[float, float, float]]]:
    """Each style's stretches, its trips' moving frames, and per stretch the emulator's true mass at its start
    with the pipeline's 95 % mass interval there (lo, true, hi) [kg]."""
    from pipelines.emulator.fleet import FleetConfig, simulate_fleet
    from pipelines.flows import run_trip

    stretches: dict[str, list] = {}
    longest: dict[str, list] = {}
    true_mass_kg: dict[str, tuple[float, float, float]] = {}
    for trip in simulate_fleet(FleetConfig(trucks=2, days=days, seed=seed)):
        if not trip.logged:
            continue
        fr = run_trip(trip.raw, DAF_CF85).frame
        found = driver_stretches(fr, DAF_CF85, trip.trip_code)
        stretches.setdefault(trip.style, []).extend(found)
        t = fr[C.T_S].to_numpy(float)
        profile = trip.truth.summary["mass_profile"]  # piecewise constant between payload drops
        for s in found:
            start_s = t[0] + float(s.name.rsplit("@", 1)[1].removesuffix("s"))
            k = min(int(np.searchsorted(t, start_s)), len(t) - 1)
            truth = [p["mass_kg"] for p in profile if p["t_s"] <= start_s + 0.5][-1]
            true_mass_kg[s.name] = (float(fr[C.MASS_LO_KG].iloc[k]), truth, float(fr[C.MASS_HI_KG].iloc[k]))
        ok = fr[C.VALID].to_numpy(bool) & ~fr[C.BRAKE].to_numpy(bool) & (fr[C.SPEED_MPS].to_numpy() > 1.0)
        longest.setdefault(trip.style, []).append(fr[ok])
    return stretches, longest, true_mass_kg


@pytest.mark.slow
def test_issue_19_fleet_seed_11_the_old_fit_fails_the_new_one_is_good() -> None:
    """``simulate-fleet --trucks 2 --days 2 --seed 11``: the aggressive driver's first trip's longest non-braking
    stretch is motorway cruise control (pedal ≈ 0 %). Fed to the thesis-pedal fit it gives the issue's
    q1s ≈ 0.8, Γ ≈ 0.92 — now failed; the driver's own accelerator stretches on the truck's model are good."""
    stretches, frames, _ = _fleet_stretches(11, 2)
    fr = frames["aggressive"][0]
    idx = np.flatnonzero(np.ones(len(fr), bool))
    old = fit_on_road(
        fr[C.T_S].to_numpy()[idx], fr[C.SPEED_MPS].to_numpy()[idx], fr[C.PEDAL_PCT].to_numpy()[idx], VehiclePedalModel()
    )
    assert old.verdict == "failed"
    for style in ("aggressive", "economical"):
        of = fit_on_road_stretches(stretches[style], DAF_CF85)
        assert of.fit.verdict == "good", (style, of.fit.quality)
        # Γ bound set on the tuning seeds 11, 5, 14, 21 with the per-segment mass (payload drops): 0.018–0.032
        # (the earlier 0.03 was set while the frame carried the laden mass on the empty leg, whose stretches the
        # force balance then excluded); the verdict's good limit is 4 × the thesis's Γ_DC 0.0134 = 0.054
        assert of.fit.gamma.gamma < 0.04
        assert all(r.startswith("force balance") for _, r in of.excluded)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [27, 40])
def test_on_road_fits_on_fleets_not_tuned_on(seed: int) -> None:
    """Seeds 27 and 40 (2 days), both styles: good verdicts, weights inside the thesis drivers' range ×/÷ 3
    (100–750), and the aggressive driver's q1s above the economical's — the emulator built the aggressive style
    with the tighter speed control (speed gain 0.7 vs 0.65 /s, pedal update 0.45 vs 0.5 s, pedal lag 0.2 vs
    0.25 s, pipelines/emulator/drivers.py). Measured over the seven seeds 11, 5, 14, 21, 27, 33, 40: 7 of 7."""
    stretches, _, true_mass_kg = _fleet_stretches(seed, 2)
    q = {}
    for style in ("aggressive", "economical"):
        of = fit_on_road_stretches(stretches[style], DAF_CF85)
        assert of.fit.verdict == "good", (style, of.fit.quality)
        assert 100.0 / 3 <= of.fit.weights.q1s <= 750.0 * 3
        assert len(of.stretches) >= 5
        # each stretch runs at the pipeline's mass of its segment (laden out, unladen after the payload drop),
        # whose 95 % interval holds the emulator's true mass
        for name, _dur in of.stretches:
            lo, truth, hi = true_mass_kg[name]
            assert lo <= truth <= hi, (name, lo, truth, hi)
        truths = [m for _, m, _ in true_mass_kg.values()]
        assert min(truths) * 0.95 <= of.model.mass_kg <= max(truths) * 1.05
        assert all(s.balance_ratio <= MAX_BALANCE_RATIO for s in stretches[style] if s.name in dict(of.stretches))
        q[style] = of.fit.weights.q1s
    assert q["aggressive"] > q["economical"], q
