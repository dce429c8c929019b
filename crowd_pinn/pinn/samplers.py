"""Collocation samplers over the space-time box (x, y, t), from scipy.stats.qmc.

uniform: i.i.d. uniform; sobol: scrambled Sobol' (balanced for powers of two); lhs: Latin
hypercube. Points inside obstacles are dropped and redrawn. ``resample_every`` k > 0 draws a fresh
set every k iterations (0 keeps one set).
"""
from __future__ import annotations

import functools

import numpy as np

from crowd_pinn.core.errors import ConfigError
from crowd_pinn.core.registry import Registry
from crowd_pinn.model import inside_boxes

__all__ = ["SAMPLERS", "SIDE_INDEX", "BoxSampler", "RadSampler"]

SAMPLERS = Registry("sampler")
SIDE_INDEX = {"x_min": 0, "x_max": 1, "y_min": 2, "y_max": 3}


class BoxSampler:
    def __init__(self, method: str, n_collocation: int, resample_every: int = 0, n_boundary: int = 512,
                 seed: int = 0):
        if int(n_collocation) <= 0:
            raise ConfigError(f"sampler.n_collocation must be a positive integer, got {n_collocation}")
        if int(n_boundary) < 0 or int(resample_every) < 0:
            raise ConfigError("sampler.n_boundary and sampler.resample_every must be >= 0")
        self.method, self.n = method, int(n_collocation)
        self.n_boundary, self.resample_every = int(n_boundary), int(resample_every)
        self.seed = int(seed)
        self.draws = 0

    def _engine(self, d, seed):
        if self.method not in ("sobol", "lhs"):
            return None
        # imported here: scipy.stats costs seconds to import, and the default sampler (uniform) never needs it
        from scipy.stats import qmc

        if self.method == "sobol":
            return qmc.Sobol(d, scramble=True, seed=seed)
        if self.method == "lhs":
            return qmc.LatinHypercube(d, seed=seed)
        return None

    def unit(self, n, d, seed):
        eng = self._engine(d, seed)
        if eng is None:
            return np.random.default_rng(seed).random((n, d))
        if self.method == "sobol":
            m = int(np.ceil(np.log2(max(n, 2))))
            return eng.random_base2(m)[:n]
        return eng.random(n)

    def interior(self, lo, hi, obstacles=(), residual=None, n=None):
        """(n, 3) points (x, y, t) in the box, outside obstacles. Each call is a new draw.
        ``residual`` (points -> PDE residual energy) is for adaptive samplers; this one ignores it."""
        seed = self.seed * 1_000_003 + self.draws
        self.draws += 1
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        out, k = [], 0
        n = self.n if n is None else int(n)
        if n == 0:
            return np.empty((0, 3))
        need = n
        while need > 0:
            p = lo + (hi - lo) * self.unit(max(need, 2) if k == 0 else 2 * need, 3, seed + 7919 * k)
            ok = ~inside_boxes(p[:, 0], p[:, 1], obstacles)
            out.append(p[ok][:need])
            need -= len(out[-1])
            k += 1
        return np.concatenate(out)[:n]

    def boundary(self, lo, hi, side: str):
        """(n_boundary/4 per side) points on one side of the rectangle, uniform in the other coordinate and t."""
        n = max(1, self.n_boundary // 4)
        rng = np.random.default_rng([self.seed, SIDE_INDEX[side], self.draws])
        p = lo + (np.asarray(hi) - lo) * rng.random((n, 3))
        axis, end = {"x_min": (0, 0), "x_max": (0, 1), "y_min": (1, 0), "y_max": (1, 1)}[side]
        p[:, axis] = (lo, hi)[end][axis]
        return p

    def due(self, iteration: int) -> bool:
        return self.resample_every > 0 and iteration > 0 and iteration % self.resample_every == 0


for _name in ("uniform", "sobol", "lhs"):
    SAMPLERS.register(_name)(functools.partial(BoxSampler, _name))  # keeps the typed signature


class RadSampler(BoxSampler):
    """Residual-based adaptive distribution (RAD; Wu, Zhu, Tan, Kartha and Lu 2023): at each
    resampling a ``share`` of the collocation points is drawn (with replacement, so the density is
    exactly p; a repeated point only counts twice) from ``n_candidates`` uniform points with probability

        p(x) ~ eps(x)^k / mean(eps^k) + c,    eps = |(f1, f2x, f2y)|^2 at x,

    the rest uniformly (k = 1, c = 1 are the paper's recommended defaults). The first set, before
    any residual exists, is uniform. The last ``keep_snapshots`` sets are kept for the figure."""

    def __init__(self, n_collocation: int, resample_every: int = 500, n_boundary: int = 512, seed: int = 0,
                 share: float = 0.5, k: float = 1.0, c: float = 1.0, n_candidates: int = 8192, keep_snapshots: int = 4):
        super().__init__("uniform", n_collocation, resample_every, n_boundary, seed)
        if not 0 <= float(share) <= 1 or float(k) < 0 or float(c) < 0 or int(n_candidates) < int(n_collocation):
            raise ConfigError("sampler=rad needs 0 <= share <= 1, k >= 0, c >= 0 and n_candidates >= n_collocation")
        self.share, self.k, self.c, self.n_candidates = float(share), float(k), float(c), int(n_candidates)
        self.keep, self.snapshots = int(keep_snapshots), []

    def probabilities(self, eps: np.ndarray) -> np.ndarray:
        w = eps ** self.k
        p = w / max(float(w.mean()), 1e-300) + self.c
        return p / p.sum()

    def interior(self, lo, hi, obstacles=(), residual=None, n=None):
        if residual is None or self.share == 0:
            pts = super().interior(lo, hi, obstacles)
        else:
            n_ad = int(round(self.share * self.n))
            cand = super().interior(lo, hi, obstacles, n=self.n_candidates)
            rng = np.random.default_rng([self.seed, self.draws, 17])
            pick = rng.choice(len(cand), n_ad, replace=True, p=self.probabilities(np.asarray(residual(cand), float)))
            pts = np.concatenate([cand[pick], super().interior(lo, hi, obstacles, n=self.n - n_ad)])
        self.snapshots = (self.snapshots + [(self.draws, pts)])[-self.keep:]
        return pts


SAMPLERS.register("rad")(RadSampler)
