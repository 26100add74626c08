"""Hessian-vector products: the forward run and the adjoint on complex
commands a + i h da carry the tangent of the gradient in their imaginary part
(kernels.branching). Checked against the gradient itself: symmetry, central
differences, and Taylor remainders of the gradient that fall as h^2."""
import numpy as np
import pytest

from kernels import layout
from kernels.costate import sweep_adjoint
from kernels.integrate import simulate

from .conftest import NUMERICS, compiled_only, level_line
from .test_costate import FEEDINGS, LINES, SPEED_PENALTY, TERMINAL, TRAIN_FIELDS, noisy_commands, slope
from .test_integrate import driver_for, empty_trajectory
from .test_storage import storage_problem

TANGENT_STEP = 1e-20


def problem_on(name):
    """test_costate's noisy two-train problems, and test_storage's (a storage
    that charges, discharges and tapers), as (trains, feeding, line, commands, direction)."""
    if name == "storage":
        trains, feeding, commands, direction = storage_problem()
        return trains, feeding, level_line(), commands, direction
    return noisy_commands(LINES[name], FEEDINGS[name], **TRAIN_FIELDS.get(name, {}))


PROBLEMS = [*sorted(LINES), "storage"]


def gradient_and_tangent(trains, feeding, line, commands, direction=None):
    """dJ'/d(a, b) (2, N, K) at ``commands`` and, along ``direction``, its
    derivative H direction, from one run on complex commands; and that run."""
    number = float if direction is None else complex
    n_store = feeding.storage_position_m.shape[0]
    traj = empty_trajectory(commands.shape[1], len(feeding.substation_emf_V), commands.shape[2], n_store, number)
    tangent = 0.0 if direction is None else 1j * TANGENT_STEP * direction
    traj.traction_command[:] = commands[0] + (tangent[0] if direction is not None else 0.0)
    traj.brake_command[:] = commands[1] + (tangent[1] if direction is not None else 0.0)
    simulate(trains, feeding, line, NUMERICS, driver_for(commands.shape[1], enabled=False), traj)
    grad = np.zeros((2,) + commands.shape[1:], number)
    storage_grad = np.zeros((2, n_store, commands.shape[2]), number)
    sweep_adjoint(trains, feeding, line, NUMERICS, traj, TERMINAL, SPEED_PENALTY, layout.no_passing(),
                  grad[0], grad[1], storage_grad[0], storage_grad[1])
    return grad.real, grad.imag / TANGENT_STEP, traj


@pytest.mark.parametrize("name", PROBLEMS)
def test_the_products_are_symmetric_and_the_real_part_is_the_run_itself(name):
    """w' H v = v' H w, each product from its own run. Measured: their
    difference is 1e-17 to 4e-17 of |w| |H v|, round-off."""
    trains, feeding, line, commands, v = problem_on(name)
    w = np.random.default_rng(5).standard_normal(v.shape) * (v != 0.0)
    gradient, _, plain = gradient_and_tangent(trains, feeding, line, commands)
    same_gradient, hv, tangent_run = gradient_and_tangent(trains, feeding, line, commands, v)
    _, hw, _ = gradient_and_tangent(trains, feeding, line, commands, w)
    # The complex run takes every branch the real one does, so its real part
    # is that run, to Newton's tolerance (1e-9 V): it takes one more Newton
    # step where the tangent has not converged with the voltages.
    np.testing.assert_allclose(tangent_run.distance_m.real, plain.distance_m, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(tangent_run.voltage_V.real, plain.voltage_V, rtol=0.0, atol=1e-8)
    np.testing.assert_allclose(same_gradient, gradient, rtol=0.0, atol=1e-9 * np.abs(gradient).max())
    assert np.abs(tangent_run.voltage_V.imag).max() > 0.0  # the tangent does reach the circuit
    asymmetry = abs(np.sum(w * hv) - np.sum(v * hw)) / (np.linalg.norm(w) * np.linalg.norm(hv))
    assert asymmetry < 1e-13


@compiled_only
@pytest.mark.parametrize("name", PROBLEMS)
def test_the_products_match_central_differences_of_the_gradient(name):
    """At h = 1e-8 central differences of the exact gradient agree with H v
    to 1e-7 to 2e-7 of its norm. At 1e-5 to 1e-7 they do not: a difference
    that long straddles the knots of the traction and brake tables (2000
    each, a few mm/s apart) on some steps, where the curvature jumps, and
    round-off takes over below 1e-8."""
    trains, feeding, line, commands, v = problem_on(name)
    _, hv, _ = gradient_and_tangent(trains, feeding, line, commands, v)
    h = 1e-8
    up, _, _ = gradient_and_tangent(trains, feeding, line, commands + h * v)
    down, _, _ = gradient_and_tangent(trains, feeding, line, commands - h * v)
    error = np.linalg.norm((up - down) / (2 * h) - hv) / np.linalg.norm(hv)
    assert error < 2e-6


def constant_force(trains):
    """The trains with flat traction and brake envelopes (two knots, 0 and
    100 m/s): no table knot for a step's speed to cross, so the gradient is
    smooth wherever no diode switches and nothing squeezes or stops."""
    knots = np.array([0.0, 100.0])
    return trains._replace(
        traction_offset=np.array([0, 2, 4]), traction_speed_mps=np.tile(knots, 2),
        traction_force_N=np.full(4, trains.traction_force_N[0] * 0.6),
        brake_offset=np.array([0, 2, 4]), brake_speed_mps=np.tile(knots, 2),
        brake_force_N=np.full(4, trains.brake_force_N[0]))


@compiled_only
@pytest.mark.parametrize("name", ["level", "rugged"])
def test_taylor_remainders_of_the_gradient_fall_at_slopes_one_and_two(name):
    """|g(x + h v) - g(x)| falls as h, |g(x + h v) - g(x) - h H v| as h^2:
    H v is the derivative of the gradient, not an approximation of it.
    Measured: the second remainder is 3.4e-5 to 3.6e-8 of the first on the
    level line and 1.1e-3 to 1.1e-5 on the rugged one (its grade breaks and
    limits), over h = 1e-5 to 1e-7, slope 1.0 of that ratio on both."""
    trains, feeding, line, commands, v = problem_on(name)
    trains = constant_force(trains)
    gradient, hv, traj = gradient_and_tangent(trains, feeding, line, commands, v)
    assert not traj.step_flags.any()
    steps = np.array([1e-5, 1e-6, 1e-7])
    first, second = [], []
    for h in steps:
        shifted, _, _ = gradient_and_tangent(trains, feeding, line, commands + h * v)
        first.append(np.linalg.norm(shifted - gradient))
        second.append(np.linalg.norm(shifted - gradient - h * hv))
    assert slope(steps, first) == pytest.approx(1.0, abs=0.05)
    assert slope(steps, second) >= 1.9
    assert second[-1] < 1e-4 * first[-1]
