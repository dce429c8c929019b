"""Forward-mode derivatives in several directions at once: a value and its tangents.

    x = (x, dx/dtheta_1, ..., dx/dtheta_P)   ->   f(x) = (f(x), f'(x) dx/dtheta_1, ...)

A :class:`Dual` holds a primal tensor of shape S and its P tangents, one tensor of shape (P, *S).
Every operation the solver, the model's source terms and the boundary kinds use has its rule here:
the primal is computed once, and the P tangents in one batched operation. A plain tensor or a
number in an operation is a constant (tangent zero). The solver code runs unchanged on Duals
(``__torch_function__`` takes torch.where, torch.cat, ..., methods take x.abs(), x.narrow(), ...).

Why not torch.autograd.forward_ad: it carries one direction per pass, and on CPU (torch 2.13) an
operation between a dual and a constant or a Python number goes through a slow path (the zero
tangent's shape is computed in Python): a pass through the solver costs about 11 primal passes,
where this costs about 1 + P.

Piecewise operations (abs, maximum, where, clamp) take the derivative of the branch the primal
takes; comparisons and float() read the primal.
"""
from __future__ import annotations

import numbers

import numpy as np
import torch

__all__ = ["Dual", "primal_of", "seeded", "tangent_of"]


def primal_of(x):
    return x.primal if isinstance(x, Dual) else x


def tangent_of(x):
    """The tangents (P, *S) of a Dual, or None for a constant."""
    return x.tangent if isinstance(x, Dual) else None


def seeded(values: dict, names) -> dict:
    """``values`` with each of ``names`` a Dual whose j-th tangent is 1 for the j-th name (the
    derivative in that value), 0 elsewhere; the others unchanged."""
    names = list(names)
    out = dict(values)
    for j, name in enumerate(names):
        tangent = torch.zeros(len(names), dtype=torch.float64)
        tangent[j] = 1.0
        out[name] = Dual(torch.as_tensor(float(values[name]), dtype=torch.float64), tangent)
    return out


def _const(x):
    """A constant operand as a tensor (numbers stay numbers: torch broadcasts them)."""
    if type(x) is float or type(x) is int:
        return float(x)
    if isinstance(x, (numbers.Number, np.number)):
        return float(x)
    return x


def _t(x) -> torch.Tensor:
    """x as a tensor; a number becomes float64 (torch.as_tensor would make it float32 and round it)."""
    if type(x) is torch.Tensor:
        return x
    return torch.tensor(float(x), dtype=torch.float64) if isinstance(x, (numbers.Number, np.number)) else x


def _lift(t: torch.Tensor, ndim: int) -> torch.Tensor:
    """Tangents (P, *s) with singleton dims inserted after P so that they broadcast against a
    primal of rank ``ndim`` (numpy broadcasting aligns the trailing dims)."""
    extra = ndim - t.dim() + 1
    return t.reshape(t.shape[0], *([1] * extra), *t.shape[1:]) if extra > 0 else t


def _full(t: torch.Tensor, shape) -> torch.Tensor:
    """Tangents broadcast to (P, *shape)."""
    if t.shape[1:] == shape:
        return t
    return _lift(t, len(shape)).expand(t.shape[0], *shape)


def _new(primal: torch.Tensor, tangent: torch.Tensor) -> "Dual":
    """A Dual from a primal tensor and its tangents (P, *primal.shape), without checks: the
    rules below build every result with this (a rule runs hundreds of times per solver stage)."""
    out = object.__new__(Dual)
    out.primal, out.tangent = primal, tangent
    return out


def _combine(primal, parts):
    """Dual(primal, sum of tangent parts), each part (P, ...) lifted to the primal's rank; a
    result with no tangent part is the plain primal."""
    parts = [p for p in parts if p is not None]
    if not parts:
        return primal
    total = _lift(parts[0], primal.dim())
    for p in parts[1:]:
        total = total + _lift(p, primal.dim())
    return _new(primal, _full(total, primal.shape))


def _scaled(tangent, factor, ndim):
    """tangent * factor with factor broadcast against the primal (rank ndim)."""
    if tangent is None:
        return None
    return _lift(tangent, ndim) * factor


# The arithmetic rules take the common cases first (Dual with Dual, Dual with a number or a plain
# tensor) with as few Python calls as possible: on the solver's small grids the Python around an
# operation costs as much as the operation itself.
def add(a, b):
    if type(a) is Dual:
        if type(b) is Dual:
            out = a.primal + b.primal
            n = out.dim()
            return _new(out, _full(_lift(a.tangent, n) + _lift(b.tangent, n), out.shape))
        out = a.primal + _const(b)
        return _new(out, _full(a.tangent, out.shape))
    if type(b) is Dual:
        out = _const(a) + b.primal
        return _new(out, _full(b.tangent, out.shape))
    return _t(_const(a) + _const(b))


def sub(a, b):
    if type(a) is Dual:
        if type(b) is Dual:
            out = a.primal - b.primal
            n = out.dim()
            return _new(out, _full(_lift(a.tangent, n) - _lift(b.tangent, n), out.shape))
        out = a.primal - _const(b)
        return _new(out, _full(a.tangent, out.shape))
    if type(b) is Dual:
        out = _const(a) - b.primal
        return _new(out, _full(-b.tangent, out.shape))
    return _t(_const(a) - _const(b))


def mul(a, b):
    if type(a) is Dual:
        pa = a.primal
        if type(b) is Dual:
            pb = b.primal
            out = pa * pb
            n = out.dim()
            return _new(out, _full(_lift(a.tangent, n) * pb + _lift(b.tangent, n) * pa, out.shape))
        pb = _const(b)
        out = pa * pb
        return _new(out, _full(_lift(a.tangent, out.dim()) * pb, out.shape))
    if type(b) is Dual:
        pa, pb = _const(a), b.primal
        out = pa * pb
        return _new(out, _full(_lift(b.tangent, out.dim()) * pa, out.shape))
    return _t(_const(a) * _const(b))


def div(a, b):
    if type(b) is not Dual:
        if type(a) is not Dual:
            return _t(_const(a) / _const(b))
        pb = _const(b)
        out = a.primal / pb
        return _new(out, _full(_lift(a.tangent, out.dim()) * (1.0 / pb), out.shape))
    pb = b.primal
    if type(a) is Dual:
        out = a.primal / pb
        n = out.dim()
        return _new(out, _full(_lift(a.tangent, n) * (1.0 / pb) + _lift(b.tangent, n) * (-out / pb), out.shape))
    out = _const(a) / pb
    return _new(out, _full(_lift(b.tangent, out.dim()) * (-out / pb), out.shape))


def power(a, b):
    if type(a) is Dual and type(b) is not Dual:
        pa, pb = a.primal, _const(b)
        out = pa ** pb
        return _new(out, _full(_lift(a.tangent, out.dim()) * (pb * pa ** (pb - 1)), out.shape))
    pa, pb = _const(primal_of(a)), _const(primal_of(b))
    out = _t(pa ** pb)
    n = out.dim()
    ta, tb = tangent_of(a), tangent_of(b)
    parts = []
    if ta is not None:
        parts.append(_scaled(ta, pb * _t(pa) ** (pb - 1), n))
    if tb is not None:
        parts.append(_scaled(tb, out * torch.log(_t(pa)), n))
    return _combine(out, parts)


def unary(a, value, slope):
    """f(a) with f(a) = ``value`` and f'(a) = ``slope`` (tensors of the primal's shape)."""
    return _new(value, _lift(a.tangent, value.dim()) * slope)


def where(cond, a, b):
    cond = primal_of(cond)
    da, db = type(a) is Dual, type(b) is Dual
    out = torch.where(cond, a.primal if da else _t(a), b.primal if db else _t(b))
    if not (da or db):
        return out
    n = out.dim()
    ta = _lift(a.tangent, n) if da else 0.0
    tb = _lift(b.tangent, n) if db else 0.0
    return _new(out, _full(torch.where(cond, ta, tb), out.shape))


def extreme(a, b, take_a):
    """maximum/minimum: the tangent of the operand the primal takes (a on ties)."""
    pa, pb = _t(primal_of(a)), _t(primal_of(b))
    return where(take_a(pa, pb), a if isinstance(a, Dual) else pa, b if isinstance(b, Dual) else pb)


def join(parts, dim: int, stacked: bool):
    """torch.cat (stacked False) or torch.stack of Duals and tensors along ``dim``."""
    primals = [_t(primal_of(p)) for p in parts]
    out = torch.stack(primals, dim) if stacked else torch.cat(primals, dim)
    P = next(t.shape[0] for t in map(tangent_of, parts) if t is not None)
    tangents = [tangent_of(p) if isinstance(p, Dual) else torch.zeros(P, *q.shape, dtype=q.dtype, device=q.device)
                for p, q in zip(parts, primals)]
    d = dim if dim < 0 else dim + 1  # a negative dim counts from the end in both
    return Dual(out, torch.stack(tangents, d) if stacked else torch.cat(tangents, d))


def index_copy(a, dim, index, source):
    """a with the slices ``index`` along ``dim`` replaced by ``source`` (out of place)."""
    out = primal_of(a).index_copy(dim, index, primal_of(source))
    ta, ts = tangent_of(a), tangent_of(source)
    if ta is None and ts is None:
        return out
    P = (ta if ta is not None else ts).shape[0]
    ta = _full(ta, out.shape) if ta is not None else torch.zeros(P, *out.shape, dtype=out.dtype, device=out.device)
    ts = _full(ts, primal_of(source).shape) if ts is not None else torch.zeros(P, *primal_of(source).shape, dtype=out.dtype,
                                                                               device=out.device)
    return Dual(out, ta.index_copy(dim if dim < 0 else dim + 1, index, ts))


_BOUNDS = (float, int, type(None))  # clamp bounds that take the fast path


def _index(idx):
    return (slice(None), *(idx if isinstance(idx, tuple) else (idx,)))


class Dual:
    """A primal tensor and its P tangents (P, *primal.shape). See the module docstring."""

    __slots__ = ("primal", "tangent")
    __array_ufunc__ = None  # numpy scalars defer to the reflected operators below

    def __init__(self, primal, tangent):
        self.primal, self.tangent = _t(primal), tangent

    # ---------------------------------------------------------------- tensor-like attributes
    shape = property(lambda self: self.primal.shape)
    dtype = property(lambda self: self.primal.dtype)
    device = property(lambda self: self.primal.device)

    def dim(self):
        return self.primal.dim()

    def __len__(self):
        return len(self.primal)

    def __float__(self):
        return float(self.primal)

    def item(self):
        return self.primal.item()

    def __repr__(self):
        return f"Dual(primal={self.primal!r}, tangents={tuple(self.tangent.shape)})"

    # ---------------------------------------------------------------- arithmetic
    __add__ = add
    __radd__ = lambda self, other: add(other, self)
    __sub__ = sub
    __rsub__ = lambda self, other: sub(other, self)
    __mul__ = mul
    __rmul__ = lambda self, other: mul(other, self)
    __truediv__ = div
    __rtruediv__ = lambda self, other: div(other, self)
    __pow__ = power
    __rpow__ = lambda self, other: power(other, self)

    def __neg__(self):
        return _new(-self.primal, -self.tangent)

    # comparisons read the primal
    __gt__ = lambda self, other: self.primal > _const(primal_of(other))
    __ge__ = lambda self, other: self.primal >= _const(primal_of(other))
    __lt__ = lambda self, other: self.primal < _const(primal_of(other))
    __le__ = lambda self, other: self.primal <= _const(primal_of(other))

    # ---------------------------------------------------------------- elementwise
    def abs(self):
        return unary(self, self.primal.abs(), torch.sign(self.primal))

    def sqrt(self):
        value = self.primal.sqrt()
        return unary(self, value, 0.5 / value)

    def exp(self):
        value = self.primal.exp()
        return unary(self, value, value)

    def log(self):
        return unary(self, self.primal.log(), 1.0 / self.primal)

    def reciprocal(self):
        return div(1.0, self)

    def clamp(self, min=None, max=None):
        if type(min) in _BOUNDS and type(max) in _BOUNDS:  # numbers: one clamp, the tangent kept inside
            p = self.primal
            inside = p >= min if max is None else (p <= max if min is None else (p >= min) & (p <= max))
            return _new(p.clamp(min, max), torch.where(inside, self.tangent, 0.0))
        out = self
        if min is not None:
            out = extreme(out, min, lambda a, b: a >= b)
        if max is not None:
            out = extreme(out, max, lambda a, b: a <= b)
        return out

    def clamp_min(self, min):
        return self.clamp(min=min)

    def clamp_max(self, max):
        return self.clamp(max=max)

    # ---------------------------------------------------------------- reductions
    def sum(self, dim=None):
        if dim is None:
            return Dual(self.primal.sum(), self.tangent.reshape(self.tangent.shape[0], -1).sum(1))
        d = dim if dim < 0 else dim + 1
        return Dual(self.primal.sum(dim), self.tangent.sum(d))

    def max(self):
        """The largest entry (a full reduction), with the tangent of that entry."""
        k = int(self.primal.argmax())
        return Dual(self.primal.reshape(-1)[k], self.tangent.reshape(self.tangent.shape[0], -1)[:, k])

    def min(self):
        k = int(self.primal.argmin())
        return Dual(self.primal.reshape(-1)[k], self.tangent.reshape(self.tangent.shape[0], -1)[:, k])

    # ---------------------------------------------------------------- shape
    def __getitem__(self, idx):
        if type(idx) is int:
            return _new(self.primal[idx], self.tangent[:, idx])
        idx = idx.primal if isinstance(idx, Dual) else idx
        return _new(self.primal[idx], self.tangent[_index(idx)])

    def index_select(self, dim, index):
        return Dual(self.primal.index_select(dim, index), self.tangent.index_select(dim if dim < 0 else dim + 1, index))

    def index_copy(self, dim, index, source):
        return index_copy(self, dim, index, source)

    def narrow(self, dim, start, length):
        d = dim if dim < 0 else dim + 1
        return _new(self.primal.narrow(dim, start, length), self.tangent.narrow(d, start, length))

    def flip(self, dim):
        dims = (dim,) if isinstance(dim, int) else tuple(dim)
        return Dual(self.primal.flip(dims), self.tangent.flip(tuple(d if d < 0 else d + 1 for d in dims)))

    def transpose(self, a, b):
        return Dual(self.primal.transpose(a, b), self.tangent.transpose(a if a < 0 else a + 1, b if b < 0 else b + 1))

    def unsqueeze(self, dim):
        return Dual(self.primal.unsqueeze(dim), self.tangent.unsqueeze(dim if dim < 0 else dim + 1))

    def expand_as(self, other):
        shape = primal_of(other).shape
        return Dual(self.primal.expand_as(primal_of(other)), _full(self.tangent, shape))

    def to(self, dtype):
        return Dual(self.primal.to(dtype), self.tangent.to(dtype))

    def clone(self):
        return Dual(self.primal.clone(), self.tangent.clone())

    def detach(self):
        return self.primal.detach()

    # ---------------------------------------------------------------- torch functions
    @classmethod
    def __torch_function__(cls, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        rule = TORCH_RULES.get(func)
        if rule is None:
            raise NotImplementedError(f"crowd_pinn.solver.tangents: no derivative rule for {func}")
        return rule(*args, **kwargs)


def _diff(a, dim=-1):
    n = primal_of(a).shape[dim]
    return sub(a.narrow(dim, 1, n - 1), a.narrow(dim, 0, n - 1)) if isinstance(a, Dual) else torch.diff(a, dim=dim)


TORCH_RULES = {
    torch.where: where,
    torch.maximum: lambda a, b: extreme(a, b, lambda x, y: x >= y),
    torch.minimum: lambda a, b: extreme(a, b, lambda x, y: x <= y),
    torch.cat: lambda parts, dim=0: join(parts, dim, stacked=False),
    torch.stack: lambda parts, dim=0: join(parts, dim, stacked=True),
    torch.exp: lambda a: a.exp(),
    torch.sqrt: lambda a: a.sqrt(),
    torch.log: lambda a: a.log(),
    torch.abs: lambda a: a.abs(),
    torch.sign: lambda a: torch.sign(primal_of(a)),
    torch.diff: _diff,
    torch.isfinite: lambda a: torch.isfinite(primal_of(a)),
    torch.zeros_like: lambda a, **kw: torch.zeros_like(primal_of(a), **kw),
    torch.ones_like: lambda a, **kw: torch.ones_like(primal_of(a), **kw),
    torch.Tensor.index_copy: index_copy,
    torch.Tensor.index_select: lambda a, dim, index: a.index_select(dim, index),
    torch.Tensor.__add__: add,
    torch.Tensor.__radd__: lambda a, b: add(b, a),
    torch.Tensor.__sub__: sub,
    torch.Tensor.__rsub__: lambda a, b: sub(b, a),
    torch.Tensor.__mul__: mul,
    torch.Tensor.__rmul__: lambda a, b: mul(b, a),
    torch.Tensor.__truediv__: div,
    torch.Tensor.__rtruediv__: lambda a, b: div(b, a),
    torch.Tensor.__pow__: power,
    torch.Tensor.__rpow__: lambda a, b: power(b, a),
    torch.Tensor.expand_as: lambda a, b: a.expand_as(primal_of(b)),
    torch.Tensor.mul: mul, torch.mul: mul,
    torch.Tensor.add: add, torch.add: add,
    torch.Tensor.sub: sub, torch.sub: sub,
    torch.Tensor.div: div, torch.div: div, torch.Tensor.true_divide: div, torch.true_divide: div,
    torch.Tensor.pow: power, torch.pow: power,
    torch.rsub: lambda a, b: sub(b, a),
    torch.Tensor.__gt__: lambda a, b: primal_of(a) > primal_of(b),
    torch.Tensor.__lt__: lambda a, b: primal_of(a) < primal_of(b),
    torch.Tensor.__ge__: lambda a, b: primal_of(a) >= primal_of(b),
    torch.Tensor.__le__: lambda a, b: primal_of(a) <= primal_of(b),
    # a plain tensor compared with a Dual (a flux limit whose cap is calibrated, met by a flux that
    # does not depend on the parameters yet): torch dispatches the method form
    torch.Tensor.gt: lambda a, b: primal_of(a) > primal_of(b), torch.gt: lambda a, b: primal_of(a) > primal_of(b),
    torch.Tensor.lt: lambda a, b: primal_of(a) < primal_of(b), torch.lt: lambda a, b: primal_of(a) < primal_of(b),
    torch.Tensor.ge: lambda a, b: primal_of(a) >= primal_of(b), torch.ge: lambda a, b: primal_of(a) >= primal_of(b),
    torch.Tensor.le: lambda a, b: primal_of(a) <= primal_of(b), torch.le: lambda a, b: primal_of(a) <= primal_of(b),
}
