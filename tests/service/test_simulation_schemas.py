"""The what-if request schemas (service/simulations/schemas.py): every bad field is named, a good spec
round-trips through the job payload, and the spec runs the numerics it describes.

These replace the hand-written ``validate_simulation_spec`` of ``pipelines/drivermodel/whatif.py``; the
cases are its tests (``tests/drivermodel/test_whatif.py``), field for field.
"""

from __future__ import annotations

import json
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from pipelines.drivermodel.aap import Framework
from pipelines.drivermodel.whatif import FeedbackTargetKind
from service.errors import Unprocessable, field_path
from service.simulations.schemas import SimulationSpec
from service.simulations.service import validate_spec

GOOD: dict[str, Any] = {
    "driver": {"weights": {"q1s": 300}},
    "frameworks": ["decentralised", "one-sided"],
    "rho1": 0.75,
    "scenarios": [{"cycle": "cshvr", "duration_s": 120}],
}


def first_field(spec: dict[str, Any]) -> str:
    with pytest.raises(ValidationError) as e:
        SimulationSpec.model_validate(spec)
    return field_path(e.value.errors()[0]["loc"])


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"frameworks": ["telepathic"]}, "frameworks[0]"),
        ({"frameworks": []}, "frameworks"),
        ({"rho1": 1.5}, "rho1"),
        ({"rho1": "0.5"}, "rho1"),
        ({"horizon_s": 0}, "horizon_s"),
        ({"horizon_s": 30, "dt_s": 0.01}, "horizon_s"),
        ({"driver": {"weights": {"q1s": -5}}}, "driver.weights.q1s"),
        ({"driver": {"weights": {"q1s": True}}}, "driver.weights.q1s"),
        ({"driver": None}, "driver"),
        ({"driver": {"weights": {}}}, "driver.weights"),
        ({"driver": {"weights": {"q9": 1}}}, "driver.weights.q9"),
        ({"driver": {"weights": {"q1s": 0}}}, "driver.weights.q1s"),
        ({"task": "car-following", "driver": {"weights": {"q1phi": 1}}}, "driver.weights.q1d"),
        ({"scenarios": [{"cycle": "nowhere"}]}, "scenarios[0].cycle"),
        ({"scenarios": [{"cycle": "cshvr"}, {"name": "x"}]}, "scenarios[1]"),
        ({"scenarios": [{"speed_mps": [1.0, 2.0]}]}, "scenarios[0].speed_mps"),
        ({"scenarios": [{"cycle": "cshvr", "duration_s": 5}]}, "scenarios[0].duration_s"),
        ({"optimise": {"limits": {"max_rms_feedback_force_n": 0}}}, "optimise.limits"),
        ({"optimise": {"limits": {"max_added_time_s": -1}}}, "optimise.limits.max_added_time_s"),
        ({"optimise": {"limits": {"colour": 1}}}, "optimise.limits.colour"),
        ({"optimise": {"q2s_grid": []}}, "optimise.q2s_grid"),
        ({"optimise": {"q2s_grid": [1.0] * 13}}, "optimise.q2s_grid"),
        ({"frameworks": ["cooperative"], "rho1": 1.0}, "rho1"),
        ({"colour": "red"}, "colour"),
        ({"feedback": {"q2s": -1}}, "feedback.q2s"),
        ({"feedback": {"r2": 0}}, "feedback.r2"),
        ({"feedback": {"t_thw_s": 11}}, "feedback.t_thw_s"),
        ({"feedback": {"colour": 1}}, "feedback.colour"),
        ({"model": "quantum"}, "model"),
        ({"pedal": "eco"}, "pedal"),
        ({"pedal": {"target": "green"}}, "pedal.target"),
        ({"pedal": {"target": "eco", "max_speed_mps": 60}}, "pedal.max_speed_mps"),
        ({"pedal": {"target": "eco", "max_accel_mps2": 0}}, "pedal.max_accel_mps2"),
        ({"pedal": {"target": "scenario", "max_speed_mps": 20}}, "pedal.max_speed_mps"),
        ({"pedal": {"haptic": "yes"}}, "pedal.haptic"),
        ({"pedal": {"colour": 1}}, "pedal.colour"),
        ({"brake": 1}, "brake"),
        ({"rho1": float("nan")}, "rho1"),
    ],
)
def test_bad_specs_are_rejected_with_the_field(change: dict[str, Any], field: str) -> None:
    assert first_field({**GOOD, **change}) == field


@pytest.mark.parametrize(
    ("maps", "field"),
    [
        ({"power_fuel": {"coefficients": {"q00": 1.0}}}, "maps.power_fuel"),
        ({"traction": {}}, "maps"),
        ("truck", "maps"),
        ({"fuel": {"coefficients": {"p00": "x"}}}, "maps.fuel"),
        ({"fuel": []}, "maps"),
    ],
)
def test_bad_maps_are_rejected_at_validation(maps: Any, field: str) -> None:
    spec = {"driver": {"weights": {"q1s": 300.0}}, "scenarios": [{"cycle": "cshvr", "duration_s": 30}], "maps": maps}
    assert first_field(spec).startswith(field)


def test_service_validation_is_a_422_naming_the_field() -> None:
    with pytest.raises(Unprocessable) as e:
        validate_spec({**GOOD, "pedal": {"target": "eco", "max_speed_mps": 60}})
    assert (
        e.value.message.startswith("pedal.max_speed_mps: ") and e.value.details[0]["parameter"] == "pedal.max_speed_mps"
    )


def test_a_good_spec_is_normalised_and_round_trips_through_the_job_payload() -> None:
    spec = SimulationSpec.model_validate(GOOD)
    payload = json.loads(json.dumps(spec.model_dump(mode="json", exclude_none=True)))
    assert payload["scenarios"] == [{"cycle": "cshvr", "modify": True, "duration_s": 120.0, "max_decel_mps2": 0.1}]
    assert payload["pedal"] == {"target": "scenario", "haptic": False} and payload["brake"] is False
    assert SimulationSpec.model_validate(payload) == spec
    w = spec.to_whatif()
    assert w.weights.q1s == 300.0 and w.frameworks == (Framework.DECENTRALISED, Framework.ONE_SIDED)
    assert w.feedback.q2s == 80.0 and w.feedback.headway.t_thw_s == 2.5  # thesis defaults when not given
    assert w.scenarios[0].t_s[-1] == pytest.approx(120.0)


def test_payloads_of_the_former_validator_still_run() -> None:
    """Jobs queued before the schema existed hold the removed validator's normalised form."""
    legacy = {
        "driver": {"weights": {"q1s": 300.0}},
        "task": "drive-cycle",
        "frameworks": ["decentralised"],
        "rho1": 0.75,
        "feedback": {"q2s": 40.0, "t_thw_s": 3.0},
        "scenarios": [{"name": "trip-0", "t_s": [0.0, 1.0, 2.0, 3.0], "speed_mps": [0.0, 1.0, 2.0, 2.0]}],
        "horizon_s": 4.0,
        "dt_s": 0.1,
        "model": "linear",
        "pedal": {"target": "eco", "haptic": True, "max_speed_mps": 15.0},
        "brake": True,
        "optimise": {"limits": {}},
    }
    w = SimulationSpec.model_validate(legacy).to_whatif()
    assert w.feedback.q2s == 40.0 and w.feedback.headway.t_thw_s == 3.0 and w.feedback.headway.l_thw_m == 5.0
    assert w.pedal.target is FeedbackTargetKind.ECO and w.pedal.max_speed_mps == 15.0 and w.pedal.haptic
    assert w.brake and w.optimise is not None and w.scenarios[0].name == "trip-0"


def test_single_framework_key_and_bare_weights_are_accepted() -> None:
    spec = SimulationSpec.model_validate(
        {"driver": {"q1s": 200.0}, "framework": "one-sided", "scenarios": [{"cycle": "cshvr"}]}
    )
    assert spec.frameworks == [Framework.ONE_SIDED] and spec.driver.weights.q1s == 200.0


@settings(max_examples=60, deadline=None)
@given(
    rho1=st.floats(allow_nan=True, allow_infinity=True),
    horizon_s=st.floats(-1, 40),
    dt_s=st.floats(0, 1),
    q1s=st.floats(-10, 2e6),
)
def test_a_spec_either_validates_within_the_documented_bounds_or_names_a_field(
    rho1: float, horizon_s: float, dt_s: float, q1s: float
) -> None:
    spec = {**GOOD, "rho1": rho1, "horizon_s": horizon_s, "dt_s": dt_s, "driver": {"weights": {"q1s": q1s}}}
    try:
        s = SimulationSpec.model_validate(spec)
    except ValidationError as exc:
        assert field_path(exc.errors()[0]["loc"]) in {"rho1", "horizon_s", "dt_s", "driver.weights.q1s"}
        return
    assert 0 <= s.rho1 <= 1 and 0 < s.horizon_s <= 30 and 0.01 <= s.dt_s <= 0.5
    assert s.horizon_s / s.dt_s <= 1000 and 0 < s.driver.weights.q1s <= 1e6
