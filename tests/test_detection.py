"""The score test and the detection limits (diagnosis/selection.py, diagnosis/detection.py): the
score against central differences, the test's false-alarm rate on null draws, its power curve
against a Monte Carlo of the statistic, and a limit that predicts how often an effect at it is found."""
import copy

import numpy as np
import pytest
import torch
from scipy import stats

from crowd_pinn.data.synthetic import simulate
from crowd_pinn.diagnosis import attribution as A
from crowd_pinn.diagnosis.detection import detection_power, limit_record, magnitude_at_power
from crowd_pinn.diagnosis.selection import ScoreTest, null_ratio, score_tests
from crowd_pinn.model import CrowdModel

from test_diagnosis import SCENE

N = 1500


@pytest.fixture(scope="module")
def scene():
    """The hall of test_diagnosis at a coarser grid, its exact state at N points and the floor."""
    cfg = copy.deepcopy(SCENE)
    cfg["grid"] = [60, 30]
    sc, sol = simulate(cfg, *cfg["grid"])
    rng = np.random.default_rng(11)
    pts = np.stack([rng.uniform(0.3, 11.7, N), rng.uniform(0.3, 5.7, N), rng.uniform(0.1, 1.9, N)], 1)
    base = CrowdModel(sc.v_max, sc.v0)
    return sc, sol, pts, base, A.state_from_solution(sol, pts)


# a stationary Gaussian field in each equation (fixed spectrum, random amplitudes) plus white noise:
# correlated like a fit's residual, and a linear functional of it is exactly Gaussian
WAVES = np.random.default_rng(7).normal(0.0, 1.5, (3, 8, 3))


def with_noise(state: A.State, pts: np.ndarray, seed: int, amp: float = 0.02) -> A.State:
    g = np.random.default_rng(seed)
    du = state.du.clone()
    for i in range(3):
        a, b = g.normal(0.0, 1.0, (2, 8))
        phase = pts @ WAVES[i].T
        field = (a * np.cos(phase) + b * np.sin(phase)).sum(1) / np.sqrt(8) + 0.5 * g.normal(0.0, 1.0, len(pts))
        du[:, i, 2] += torch.as_tensor(amp * field)
    return A.State(state.X, state.u, du, state.lap)


def test_the_score_is_minus_the_cost_slope_over_the_effects_free_direction_by_central_differences(scene):
    sc, _, pts, base, s = scene
    noisy = with_noise(s, pts, 1)
    floor = A.rms(A.residual(base, noisy, sc.truth))
    p0 = {"alpha": 1.55, "c": 1.25}  # off the optimum: the projection keeps z first-order exact anyway
    for effect in ("pressure", "viscosity", "anticipation"):
        model = A.with_effects(base, [effect])
        names = ["alpha", "c", A.magnitude(effect)]
        fixed = {**A.effect_init(effect), **p0}
        scale = {k: floor[k] * np.sqrt(N) for k in A.COMPONENTS}

        def vec(theta):
            f = A.residual(model, noisy, {**fixed, **dict(zip(names, theta))})
            return np.concatenate([(f[k] / scale[k]).numpy() for k in A.COMPONENTS])

        theta = np.array([p0["alpha"], p0["c"], 0.0])
        cols = []
        for i in range(3):
            step = np.zeros(3)
            step[i] = 1e-6
            cols.append((vec(theta + step) - vec(theta - step)) / 2e-6)
        J = np.stack(cols, 1)
        h = J[:, 2] - J[:, :2] @ np.linalg.lstsq(J[:, :2], J[:, 2], rcond=None)[0]
        z = -(h @ vec(theta)) / np.linalg.norm(h)
        got = A.score(base, noisy, p0, effect, floor)
        assert abs(got - z) <= 1e-6 * max(abs(z), 1e-3), (effect, got, z)


def test_on_data_without_an_effect_the_score_test_selects_at_most_its_stated_false_alarm_rate(scene):
    """160 null diagnoses, each data draw and its 4 twins independent, all sharing one more smooth
    field (what the network's reconstruction error of one flow puts into data and twins alike): the
    ratio is Student-t with 3 degrees of freedom (Kolmogorov-Smirnov), and the share of diagnoses
    that select something stays within the binomial spread of the stated 0.05. The normal's
    critical value in place of the t's selects beyond that spread on the same draws: the t is what
    holds the rate."""
    sc, _, pts, base, exact = scene
    s = with_noise(exact, pts, 424242)  # the shared part
    floor = A.rms(A.residual(base, with_noise(s, pts, 0), sc.truth))
    candidates, K, trials = ["viscosity", "anticipation"], 4, 160
    critical = ScoreTest(false_alarm=0.05).critical_t(len(candidates), K)
    normal = stats.norm.isf(0.05 / len(candidates))
    ratios, best = [], []
    for trial in range(trials):
        data = with_noise(s, pts, 1000 + trial)
        twins = [(with_noise(s, pts, 10_000 + 10 * trial + j), sc.truth) for j in range(K)]
        rows = score_tests(base, data, sc.truth, twins, candidates, floor)
        ratios += [r["t"] for r in rows if r["effect"] == "viscosity"]
        best.append(max(r["t"] for r in rows))
    bound = stats.binom.ppf(0.999, trials, 0.05)
    assert stats.kstest(ratios, stats.t(K - 1).cdf).pvalue > 1e-3
    assert (np.array(best) > critical).sum() <= bound, (np.array(best) > critical).sum()
    assert (np.array(best) > normal).sum() > bound, (np.array(best) > normal).sum()


def test_the_power_curve_is_the_noncentral_t_tail_of_a_monte_carlo_of_the_statistic():
    """The two-sample ratio of null_ratio, simulated with an offset the data and the twins share."""
    rng = np.random.default_rng(5)
    sd, offset, K = 0.3, 0.7, 4
    gain, critical = 2.0, stats.t.isf(0.01, K - 1)
    spread = sd * np.sqrt(1 + 1 / K)  # the yardstick's expectation: what the limit divides by
    for m in (0.1, 0.4, 0.8):
        z = offset + gain * m + sd * rng.normal(size=200_000)
        null = offset + sd * rng.normal(size=(200_000, K))
        t = (z - null.mean(1)) / (null.std(1, ddof=1) * np.sqrt(1 + 1 / K))
        assert abs((t > critical).mean() - float(detection_power(m, gain, spread, critical, K))) < 0.005
    limit = magnitude_at_power(0.8, gain, spread, critical, K)
    assert abs(float(detection_power(limit, gain, spread, critical, K)) - 0.8) < 1e-6
    assert magnitude_at_power(0.8, -1.0, spread, critical, K) == float("inf")


def test_the_limit_from_one_injection_predicts_how_often_an_effect_at_it_is_selected(scene):
    """Viscosity injected into the exact state once (mu 0.1, one noise draw) gives a limit; data at
    that limit with fresh noise are selected in about the stated power of draws."""
    sc, _, pts, base, s = scene
    floor = A.rms(A.residual(base, with_noise(s, pts, 0), sc.truth))
    K, power = 4, 0.8
    twins = [(with_noise(s, pts, 50 + j), sc.truth) for j in range(K)]
    null_z = [A.score(base, st, p, "viscosity", floor) for st, p in twins]

    def solved(mu):
        cfg = copy.deepcopy(SCENE)
        cfg.update(grid=[60, 30], effects=["viscosity"])
        cfg["truth"]["mu"] = mu
        return A.state_from_solution(simulate(cfg, *cfg["grid"])[1], pts)

    critical = ScoreTest(0.05).critical_t(5, K)
    z_inj = A.score(base, with_noise(solved(0.1), pts, 77), sc.truth, "viscosity", floor)
    rec = limit_record("viscosity", 0.1, z_inj, null_z, critical, power)
    assert rec["limit"] > 0 and rec["limit_range"][0] <= rec["limit"] <= rec["limit_range"][1]
    at_limit = solved(rec["limit"])
    draws = 120
    hits = 0
    for d in range(draws):
        z = A.score(base, with_noise(at_limit, pts, 3000 + d), sc.truth, "viscosity", floor)
        fresh = [A.score(base, with_noise(s, pts, 9000 + 10 * d + j), sc.truth, "viscosity", floor) for j in range(K)]
        hits += null_ratio(z, fresh)[0] > critical
    # the limit carries the error of one injected draw: the power at it lies within its range's
    lo, hi = (float(detection_power(m, rec["gain"], rec["null_spread"], critical, K)) for m in rec["limit_range"][::-1])
    observed = hits / draws
    assert 0.8 * min(lo, hi) - 0.1 <= observed <= max(lo, hi) + 0.1, (observed, lo, hi, rec)
