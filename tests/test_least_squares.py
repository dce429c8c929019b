"""The bounded least-squares solver of the calibration (forecast/least_squares.py) against
scipy's solvers on problems with known minima: a linear problem in a box (scipy's lsq_linear),
Rosenbrock's zero-residual valley, and a large-residual exponential fit, where the structured
secant term must save passes over plain Gauss–Newton."""
import numpy as np
import pytest
from scipy.optimize import least_squares, lsq_linear

from crowd_pinn.forecast.least_squares import projected_gradient, secant_update, solve_bounded


def test_a_linear_problem_in_a_box_ends_on_scipys_constrained_solution():
    rng = np.random.default_rng(3)
    A, b = rng.normal(size=(40, 5)), rng.normal(size=40) * 3
    lo, hi = np.full(5, -0.2), np.full(5, 0.3)
    exact = lsq_linear(A, b, bounds=(lo, hi), tol=1e-14).x
    assert ((exact <= lo + 1e-9) | (exact >= hi - 1e-9)).any()  # some bound is active
    fit = solve_bounded(lambda x: (A @ x - b, A), np.zeros(5), lo, hi, ftol=1e-14, gtol=1e-12, max_passes=60)
    assert fit.converged
    np.testing.assert_allclose(fit.x, exact, atol=1e-7)
    assert fit.optimality < 1e-6


def test_rosenbrock_zero_residual_valley_is_found():
    def rj(x):
        return np.array([10 * (x[1] - x[0] ** 2), 1 - x[0]]), np.array([[-20 * x[0], 10.0], [-1.0, 0.0]])

    fit = solve_bounded(rj, [-1.2, 1.0], [-5, -5], [5, 5], ftol=1e-15, gtol=1e-12, max_passes=200)
    assert fit.converged
    np.testing.assert_allclose(fit.x, [1.0, 1.0], atol=1e-6)


def test_a_small_fall_along_a_flat_valley_far_from_its_minimum_is_not_convergence():
    # Rosenbrock's valley under a large residual that no parameter moves (C = 30 in two entries):
    # damped steps along the curved floor each lower the cost by less than ftol of itself while
    # the minimum (1, 1), cost C^2, is still 23x ftol of the cost away. Converged must mean that
    # what is left to gain is below ftol, as the known minimum measures it.
    C, weight, ftol = 30.0, 0.1, 1e-6

    def rj(x):
        r = np.array([C, C, 10 * (x[1] - x[0] ** 2), weight * (1 - x[0])])
        return r, np.array([[0.0, 0.0], [0.0, 0.0], [-20 * x[0], 10.0], [-weight, 0.0]])

    fit = solve_bounded(rj, [-1.2, 1.0], [-5, -5], [5, 5], ftol=ftol, gtol=1e-12, max_passes=400)
    assert fit.converged
    left_to_gain = fit.cost - C ** 2
    assert 0.0 <= left_to_gain <= ftol * fit.cost


def exponential_problem():
    rng = np.random.default_rng(2)
    t = np.linspace(0, 2, 30)
    y = 2.0 * np.exp(-1.3 * t) + rng.normal(0, 1.5, t.size)  # a large residual at the minimum

    def rj(x):
        e = np.exp(x[1] * t)
        return x[0] * e - y, np.stack([e, x[0] * t * e], axis=1)

    return rj


def test_a_large_residual_fit_matches_scipy_and_the_secant_term_saves_passes():
    rj = exponential_problem()
    lo, hi = np.array([0.1, -5.0]), np.array([10.0, 5.0])
    ref = least_squares(lambda x: rj(x)[0], [1.0, -0.5], jac=lambda x: rj(x)[1], bounds=(lo, hi),
                        ftol=1e-15, xtol=1e-15, gtol=1e-15)
    structured = solve_bounded(rj, [1.0, -0.5], lo, hi, ftol=1e-12, gtol=1e-10, max_passes=200)
    plain = solve_bounded(rj, [1.0, -0.5], lo, hi, ftol=1e-12, gtol=1e-10, max_passes=200, structured=False)
    assert structured.converged and plain.converged
    np.testing.assert_allclose(structured.x, ref.x, rtol=1e-5)
    np.testing.assert_allclose(structured.cost, ref.cost, rtol=1e-10)
    assert structured.passes < 0.6 * plain.passes  # 8 against 20: Gauss–Newton converges only linearly here


def test_the_budget_stops_the_fit_unconverged():
    rj = exponential_problem()
    fit = solve_bounded(rj, [5.0, 1.0], [0.1, -5.0], [10.0, 5.0], max_passes=2)
    assert not fit.converged and fit.passes == 2 and fit.message == "the evaluation budget ran out"


def test_cheap_trials_give_the_same_minimum_and_count_as_passes():
    rj = exponential_problem()
    calls = {"r": 0}

    def residual(x):
        calls["r"] += 1
        return rj(x)[0]

    lo, hi = [0.1, -5.0], [10.0, 5.0]
    a = solve_bounded(rj, [9.0, 3.0], lo, hi, ftol=1e-12, max_passes=200, residual=residual)
    b = solve_bounded(rj, [9.0, 3.0], lo, hi, ftol=1e-12, max_passes=200)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-5)
    assert calls["r"] > 0 and a.passes >= calls["r"]


def test_the_projected_gradient_drops_entries_held_by_a_bound():
    x, lo, hi = np.array([0.0, 0.5, 1.0]), np.zeros(3), np.ones(3)
    g = np.array([2.0, 3.0, -1.0])  # pushes x0 below 0 and x2 above 1: both held
    np.testing.assert_array_equal(projected_gradient(g, x, lo, hi), [0.0, 3.0, 0.0])
    np.testing.assert_array_equal(projected_gradient(-g, x, lo, hi), [-2.0, -3.0, 1.0])


def test_the_secant_update_satisfies_the_structured_secant_equation():
    rng = np.random.default_rng(1)
    S = np.diag([0.5, -0.2, 0.1])
    s, y, ys = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    y = y if y @ s > 0 else -y
    new = secant_update(S, s, y, ys)
    tau = min(1.0, abs(s @ ys) / abs(s @ S @ s))
    np.testing.assert_allclose(new, new.T, atol=1e-14)
    np.testing.assert_allclose(new @ s, ys + (tau * S @ s - tau * S @ s), atol=1e-12)  # S+ s = y#


def test_a_rough_cost_that_rejects_every_step_is_a_stall_not_a_convergence():
    """A residual whose Jacobian points the wrong way (as a rough residual's local slope can):
    every trial raises the cost, the step shrinks below xtol, and the fit says it stalled."""
    fit = solve_bounded(lambda x: (np.array([x[0] - 1.0]), np.array([[-1.0]])), [0.0], [-5.0], [5.0], max_passes=200)
    assert fit.status == 3 and not fit.converged and fit.message.startswith("stalled")
    assert fit.optimality > 0.5
