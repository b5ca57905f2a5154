"""Traction force balance (§2.2.6) and wheel force from engine torque."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.trip.gradient import force_balance_grade
from pipelines.trip.traction import aero_force_n, traction_forces, wheel_force_from_torque_n
from pipelines.truck import DAF_CF85, G_MPS2


def test_components_match_hand_calculation() -> None:
    v, a, th, m = 20.0, 0.1, 0.02, 40000.0
    tf = traction_forces(np.array([v]), np.array([a]), np.array([th]), m, DAF_CF85)
    assert tf.inertia_n[0] == pytest.approx(m * a)
    assert tf.grade_n[0] == pytest.approx(m * G_MPS2 * np.sin(th))
    assert tf.aero_n[0] == pytest.approx(0.5 * 1.225 * 6.62 * v * v)
    assert tf.roll_n[0] == pytest.approx(m * G_MPS2 * 0.00662 * np.cos(th))
    assert tf.traction_n[0] == pytest.approx(tf.inertia_n[0] + tf.grade_n[0] + tf.aero_n[0] + tf.roll_n[0])
    assert aero_force_n(np.array([-3.0]), 1.0)[0] < 0  # drag opposes the motion


def test_wheel_force_from_torque_and_unknown_gear() -> None:
    F = wheel_force_from_torque_n(np.array([50.0, 50.0]), np.array([12, 0]), DAF_CF85)
    assert F[0] == pytest.approx(0.92 * 0.5 * 2100 * 1.0 * 2.69 / 0.5)
    assert np.isnan(F[1])


def test_force_balance_grade_inverts_the_balance() -> None:
    rng = np.random.default_rng(1)
    v = rng.uniform(5, 25, 200)
    a = rng.normal(0, 0.3, 200)
    th = rng.uniform(-0.06, 0.06, 200)
    m = 38000.0
    tf = traction_forces(v, a, th, m, DAF_CF85)
    got = force_balance_grade(tf.traction_n, a, tf.aero_n, m, DAF_CF85.crr)
    np.testing.assert_allclose(got, th, atol=1e-12)
