"""Bounded nonlinear least squares for calibration by simulation, one solver pass per iterate.

    minimise  f(z) = 1/2 ||r(z)||^2   over the box  lo <= z <= hi

where one call ``residual_jacobian(z) -> (r, J)`` (a forward-mode pass through the solver)
gives the residual and its exact Jacobian together, so an iterate costs one pass and never a
separate residual evaluation.

The model of f around z is quadratic with the structured Hessian of Dennis, Gay and Welsch
(NL2SOL):

    H = J^T J + S,    S ~ sum_i r_i nabla^2 r_i

Gauss–Newton (S = 0) converges only linearly when the residual at the minimum is large, as it is
on measured crowds (the model misses part of the signal): its steps undershoot by the same
factor each iteration. S is built from the exact gradients already at hand by the structured
secant update, with s = z+ - z, y = J+^T r+ - J^T r and y# = (J+ - J)^T r+ (so that
(J+^T J+ + S+) s = y):

    S+ = tau S + [w y^T + y w^T] / (y^T s) - (w^T s) y y^T / (y^T s)^2,   w = y# - tau S s,
    tau = min(1, |s^T y#| / |s^T S s|)   (NL2SOL's sizing: S shrinks when it overshoots)

Each step solves (H_FF + lambda D_FF) p_F = -g_F on the free set F (parameters not held on a
bound by a gradient that pushes outward; D = diag(J^T J)), projects z + p onto the box and is
accepted when the cost falls; lambda follows Nielsen's rule from the gain ratio. Where H is not
positive definite on F, or the augmented model predicted worse than Gauss–Newton at the last
step, or the last trial was rejected, the step falls back to Gauss–Newton.

Stops (``status``): the cost fell by less than ``ftol`` of itself over an accepted step and a full
Gauss–Newton step from there predicts a fall below ``ftol`` of the cost too (2; NL2SOL's relative
function convergence: a small fall alone also happens along a flat valley far from its minimum), the
projected gradient's largest entry fell below ``gtol`` (1) — both converged; rejected trials
shrank the step below ``xtol`` (3, stalled: not converged, the residual is rough at that scale or
the derivatives are wrong; 4, converged, where the gradient has fallen to 1e-6 of the start's and
only round-off is left), or ``max_passes`` passes were spent (0, not converged).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = ["CONVERGED", "LsqResult", "STATUS", "projected_gradient", "solve_bounded"]

STATUS = {0: "the evaluation budget ran out", 1: "gradient tolerance (gtol)", 2: "cost change below ftol",
          3: "stalled: no step longer than xtol lowers the cost", 4: "step below xtol at a vanished gradient"}
# a stall is not a minimum (rejected trials shrank the step while the gradient stayed), unless the
# gradient has fallen to 1e-6 of the start's: then the cost is at round-off (4)
CONVERGED = (1, 2, 4)


@dataclass
class LsqResult:
    x: np.ndarray
    fun: np.ndarray       # r at x
    jac: np.ndarray       # J at x
    cost: float           # 1/2 ||r||^2
    status: int           # STATUS
    passes: int           # residual-and-Jacobian passes spent
    iterations: int       # accepted steps
    optimality: float     # largest entry of the projected gradient at x

    @property
    def converged(self) -> bool:
        return self.status in CONVERGED

    @property
    def message(self) -> str:
        return STATUS[self.status]


def projected_gradient(g: np.ndarray, x: np.ndarray, lo: np.ndarray, hi: np.ndarray, edge: float = 1e-10) -> np.ndarray:
    """g with the entries zeroed whose parameter sits on a bound that g pushes it through (the
    first-order optimality of a box-constrained problem)."""
    held = ((x <= lo + edge) & (g > 0)) | ((x >= hi - edge) & (g < 0))
    return np.where(held, 0.0, g)


def secant_update(S: np.ndarray, s: np.ndarray, y: np.ndarray, y_sharp: np.ndarray) -> np.ndarray:
    """The Dennis–Gay–Welsch structured update of S (module docstring); S unchanged where the
    curvature condition y^T s > 0 fails."""
    ys = float(y @ s)
    if ys <= 1e-12 * max(float(np.linalg.norm(y) * np.linalg.norm(s)), 1e-300):
        return S
    sSs = float(s @ S @ s)
    tau = 1.0 if abs(sSs) < 1e-300 else min(1.0, abs(float(s @ y_sharp)) / abs(sSs))
    w = y_sharp - tau * (S @ s)
    return tau * S + (np.outer(w, y) + np.outer(y, w)) / ys - float(w @ s) * np.outer(y, y) / ys ** 2


def model_step(H: np.ndarray, D: np.ndarray, g: np.ndarray, free: np.ndarray, damping: float) -> np.ndarray | None:
    """p with p_F = -(H_FF + damping D_FF)^-1 g_F and 0 off F; None when that matrix is not
    positive definite."""
    p = np.zeros_like(g)
    if not free.any():
        return p
    A = H[np.ix_(free, free)] + damping * np.diag(D[free])
    try:
        L = np.linalg.cholesky(A)
    except np.linalg.LinAlgError:
        return None
    p[free] = -np.linalg.solve(L.T, np.linalg.solve(L, g[free]))
    return p


def box_step(H, D, g, x, lo, hi, free, damping) -> np.ndarray:
    """The damped model step on the free set that stays in the box: a parameter whose step would
    leave it is pinned on that bound and the others re-solved with it there (at most n rounds),
    so the step minimises the model on the face it ends on rather than being cut afterwards."""
    p, pinned = np.zeros_like(g), np.zeros(len(g), bool)
    A = H + damping * np.diag(D)
    for _ in range(len(g)):
        F = free & ~pinned
        if F.any():
            rhs = g[F] + A[np.ix_(F, pinned)] @ p[pinned]
            try:
                p[F] = -np.linalg.solve(A[np.ix_(F, F)], rhs)
            except np.linalg.LinAlgError:
                p[F] = -rhs / D[F]
        out = F & ((x + p < lo) | (x + p > hi))
        if not out.any():
            break
        p[out] = np.clip(x + p, lo, hi)[out] - x[out]
        pinned |= out
    return np.clip(x + p, lo, hi) - x


def solve_bounded(residual_jacobian: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], x0, lo, hi,
                  ftol: float = 1e-6, gtol: float = 1e-8, xtol: float = 1e-10, max_passes: int = 40,
                  structured: bool = True, residual: Callable[[np.ndarray], np.ndarray] | None = None) -> LsqResult:
    """Minimise 1/2 ||r(x)||^2 on the box [lo, hi] from x0 (module docstring). ``structured=False``
    keeps S = 0 (plain Gauss–Newton / Levenberg–Marquardt). ``residual`` (r alone, cheaper than a
    pass with J) tries the step after a rejected one: a rejected trial then costs a residual, and
    an accepted one a residual and a pass."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    x = np.clip(np.asarray(x0, float), lo, hi)
    r, J = residual_jacobian(x)
    passes, iterations, n = 1, 0, len(x)
    S, use_s, damping, grow, cheap_trial = np.zeros((n, n)), False, 1e-3, 2.0, False
    first_optimality = None  # the start's projected gradient: the scale a vanished gradient is judged by
    while True:
        f, g = 0.5 * float(r @ r), J.T @ r
        pg = projected_gradient(g, x, lo, hi)
        optimality = float(np.max(np.abs(pg), initial=0.0))
        first_optimality = optimality if first_optimality is None else first_optimality
        if optimality < gtol or passes >= max_passes:
            return LsqResult(x, r, J, f, 1 if optimality < gtol else 0, passes, iterations, optimality)
        free, JtJ = pg != 0.0, J.T @ J
        D = marquardt_scale(JtJ)
        H = JtJ + S if use_s and model_step(JtJ + S, D, g, free, 0.0) is not None else JtJ
        step = box_step(H, D, g, x, lo, hi, free, damping)
        if np.linalg.norm(step) <= xtol * (xtol + np.linalg.norm(x)):
            vanished = optimality <= 1e-6 * first_optimality
            return LsqResult(x, r, J, f, 4 if vanished else 3, passes, iterations, optimality)
        predicted = -(float(g @ step) + 0.5 * float(step @ H @ step))
        if cheap_trial and residual is not None:
            r_new, J_new = residual(x + step), None
        else:
            r_new, J_new = residual_jacobian(x + step)
        passes += 1
        f_new = 0.5 * float(r_new @ r_new)
        if not f_new < f:  # not finite, or no lower: a shorter, more gradient-like step next
            damping, grow, cheap_trial = damping * grow, grow * 2.0, True
            use_s = False  # a rejected step retries on the Gauss–Newton model
            continue
        # the model's quality sets the damping; a fall the model did not predict is taken as it is
        gain = (f - f_new) / predicted if predicted > 0 else 0.5
        if J_new is None:
            r_new, J_new = residual_jacobian(x + step)
            passes += 1
        if structured:
            S, use_s = structured_model(S, step, g, JtJ, J, J_new, r_new, f - f_new)
        damping, grow, cheap_trial = damping * max(1.0 / 3.0, 1.0 - (2.0 * gain - 1.0) ** 3), 2.0, False
        x, r, J, iterations = x + step, r_new, J_new, iterations + 1
        if f - f_new < ftol * f and predicted_fall(J, r, x, lo, hi) <= ftol * f_new:
            optimality = float(np.max(np.abs(projected_gradient(J.T @ r, x, lo, hi)), initial=0.0))
            return LsqResult(x, r, J, f_new, 2, passes, iterations, optimality)


def marquardt_scale(JtJ: np.ndarray) -> np.ndarray:
    """D = diag(J^T J), floored so that a parameter the residual does not see still gets a step scale."""
    return np.maximum(np.diag(JtJ), 1e-12 * max(np.max(np.diag(JtJ), initial=0.0), 1.0))


def predicted_fall(J: np.ndarray, r: np.ndarray, x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """The fall of 1/2 ||r||^2 that a full, undamped Gauss–Newton step from x, kept in the box,
    predicts: 0 at a minimum. A small actual fall alone is no minimum: along a flat valley
    floor (c of v_e where the data never reach the jam) damped steps gain little each while the
    minimum is still far; NL2SOL's relative function convergence asks the model instead."""
    g = J.T @ r
    free = projected_gradient(g, x, lo, hi) != 0.0
    JtJ = J.T @ J
    D = marquardt_scale(JtJ)
    step = box_step(JtJ, D, g, x, lo, hi, free, 0.0)
    return max(-(float(g @ step) + 0.5 * float(step @ JtJ @ step)), 0.0)


def structured_model(S, step, g, JtJ, J, J_new, r_new, fall: float) -> tuple[np.ndarray, bool]:
    """(S+, whether the next step uses it): S+ by the secant update; used after the first step,
    and then while the model with S predicted this step's ``fall`` of the cost at least as well
    as Gauss–Newton did (a rejected step falls back to Gauss–Newton in :func:`solve_bounded`)."""
    linear = float(g @ step)
    with_s = -(linear + 0.5 * float(step @ (JtJ + S) @ step))
    gauss_newton = -(linear + 0.5 * float(step @ JtJ @ step))
    S_new = secant_update(S, step, J_new.T @ r_new - g, (J_new - J).T @ r_new)
    use = not np.allclose(S, 0.0) and abs(fall - with_s) <= abs(fall - gauss_newton)
    return S_new, use or np.allclose(S, 0.0)
