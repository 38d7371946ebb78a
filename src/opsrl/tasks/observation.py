"""Observation models as declared data (design.md, Extension and layering).

A task names the plain-data *quantities* its state summary offers (arrays (N,) or (N, size)),
and each observation model is a tuple of :class:`Feature` s: a quantity, optionally a slice of
its components, divided by a scale, then optionally reduced (Euclidean norm, largest absolute
value). From that one declaration derive

* the observation function :meth:`ObservationModels.observe`, batched and written against an
  array namespace ``xp`` (numpy, or jax.numpy inside a jitted step);
* the dimension of every model (:attr:`ObservationModels.dims`);
* the inverse :meth:`ObservationModels.invert`: the summary keys a shield's abstraction reads
  (declared as :class:`Readout` s), recovered from an observation batch, which is what the
  greedy-safe heuristic (paper Algorithm 2) and observation-level shields need.

Adding an observation model is one entry in ``models``. Scales are numbers or names of
:class:`~opsrl.tasks.base.Params` attributes (a tuple multiplies them left to right), so a
model follows the task's parameters (e.g. ``obs_length_km``) without code.

Order of operations, kept exactly so that observations are bit-identical to the hand-written
functions they replace: slice, divide by the scale, reduce; a derived quantity is the sum of
its terms (a coefficient of -1 is a subtraction).
"""

from __future__ import annotations

import functools
import operator
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

Scale = float | str | tuple[float | str, ...]
"""A number, a name of a Params attribute, or a tuple of those multiplied left to right."""

Reduction = Literal["none", "norm", "max_abs"]
"""``none``: every component; ``norm``: sqrt of the sum of squares; ``max_abs``: max |x|."""

_REDUCTIONS = ("none", "norm", "max_abs")


@dataclass(frozen=True)
class Quantity:
    """A plain-data quantity of the state summary.

    Attributes:
        name: key in the mapping handed to :meth:`ObservationModels.observe`.
        size: number of components; 1 means an (N,) array, otherwise (N, size).
        unit: physical unit (documentation), e.g. ``km`` or ``km, km/s``.
        terms: a derived quantity is ``sum(coef * quantity)`` over these (name, coef) pairs
            (e.g. a control error ``x_est - x_ref``); empty for a quantity the task supplies.
    """

    name: str
    size: int = 1
    unit: str = ""
    terms: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True)
class Feature:
    """One block of an observation: ``reduce(quantity[components] / scale)``.

    Attributes:
        quantity: a :class:`Quantity` name.
        reduce: ``none`` (one column per component), ``norm`` or ``max_abs`` (one column).
        scale: divides the quantity (see :data:`Scale`); makes the feature dimensionless.
        components: ``(start, stop)`` slice of a vector quantity; None takes all of them.
    """

    quantity: str
    reduce: Reduction = "none"
    scale: Scale = 1.0
    components: tuple[int, int] | None = None


@dataclass(frozen=True)
class Readout:
    """A summary key that observations must give back: ``reduce(quantity[components])``.

    These are the keys a task's shield abstraction classifies (e.g. ``control_error_km``),
    in the quantity's own unit.
    """

    key: str
    quantity: str
    reduce: Reduction = "none"
    components: tuple[int, int] | None = None


def resolve_scale(scale: Scale, params: Any) -> float:
    """The number a :data:`Scale` stands for under ``params`` (left-to-right product)."""
    parts = scale if isinstance(scale, tuple) else (scale,)
    values = [float(getattr(params, p)) if isinstance(p, str) else float(p) for p in parts]
    return functools.reduce(operator.mul, values)


@dataclass(frozen=True)
class _Block:
    """Where one feature sits in the observation vector."""

    feature: Feature
    start: int
    stop: int
    span: tuple[int, int]  # component slice of the quantity it covers


@dataclass(frozen=True)
class ObservationModels:
    """A task's quantities, its observation models and the readouts they must give back.

    Attributes:
        quantities: every quantity the models may name (supplied or derived).
        models: observation model name -> its features, in observation order.
        readouts: summary keys every model must recover (:meth:`invert`); checked here.
    """

    quantities: tuple[Quantity, ...]
    models: Mapping[str, tuple[Feature, ...]]
    readouts: tuple[Readout, ...] = ()
    _layout: dict[str, tuple[_Block, ...]] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        q = self.by_name
        if len(q) != len(self.quantities):
            raise ValueError("quantity names must be unique")
        for quantity in self.quantities:
            for name, _ in quantity.terms:
                if name not in q or q[name].terms or q[name].size != quantity.size:
                    raise ValueError(
                        f"derived quantity {quantity.name!r}: term {name!r} must be a supplied "
                        f"quantity of size {quantity.size}"
                    )
        layout = {m: self._lay_out(m, feats) for m, feats in self.models.items()}
        object.__setattr__(self, "_layout", layout)
        for model in self.models:
            for r in self.readouts:
                self._readout_plan(model, r)  # raises if the model cannot give it back

    @property
    def by_name(self) -> dict[str, Quantity]:
        """Quantity name -> declared :class:`Quantity`."""
        return {q.name: q for q in self.quantities}

    @property
    def dims(self) -> dict[str, int]:
        """Observation model name -> dimension."""
        return {m: (blocks[-1].stop if blocks else 0) for m, blocks in self._layout.items()}

    def _span(
        self, quantity: str, components: tuple[int, int] | None, where: str
    ) -> tuple[int, int]:
        q = self.by_name.get(quantity)
        if q is None:
            raise ValueError(f"{where}: unknown quantity {quantity!r}")
        lo, hi = components if components is not None else (0, q.size)
        if not 0 <= lo < hi <= q.size:
            raise ValueError(
                f"{where}: components {components} outside {quantity!r} (size {q.size})"
            )
        if components is not None and q.size == 1:
            raise ValueError(f"{where}: {quantity!r} is a scalar; it has no components")
        return lo, hi

    def _lay_out(self, model: str, features: Sequence[Feature]) -> tuple[_Block, ...]:
        blocks, col = [], 0
        for f in features:
            where = f"observation model {model!r}"
            if f.reduce not in _REDUCTIONS:
                raise ValueError(f"{where}: reduce={f.reduce!r}, expected one of {_REDUCTIONS}")
            lo, hi = self._span(f.quantity, f.components, where)
            width = hi - lo if f.reduce == "none" else 1
            blocks.append(_Block(f, col, col + width, (lo, hi)))
            col += width
        return tuple(blocks)

    def check_model(self, model: str) -> None:
        """KeyError unless ``model`` is one of the declared observation models."""
        if model not in self.models:
            raise KeyError(model)

    # -- forward -------------------------------------------------------------------------
    def observe(self, values: Mapping[str, Any], model: str, params: Any, xp: Any = np) -> Any:
        """Observation (N, dim) of ``model`` from the supplied quantities (float64 arrays).

        Derived quantities are computed here from their terms. Callers cast to float32.
        """
        cache: dict[str, Any] = {}
        cols = []
        for b in self._layout[model]:
            f = b.feature
            v = self._value(f.quantity, values, cache, xp)
            if f.components is not None:
                v = v[:, b.span[0] : b.span[1]]
            scale = resolve_scale(f.scale, params)
            if scale != 1.0:
                v = v / scale
            if f.reduce != "none":  # over columns: numpy reduces a short last axis slowly
                c = [v[:, i] for i in range(v.shape[1])]
                if f.reduce == "norm":
                    v = xp.sqrt(functools.reduce(operator.add, [a * a for a in c]))[:, None]
                else:  # max_abs
                    v = functools.reduce(xp.maximum, [xp.abs(a) for a in c])[:, None]
            elif v.ndim == 1:
                v = v[:, None]
            cols.append(v)
        return xp.concatenate(cols, axis=-1)

    def _value(self, name: str, values: Mapping[str, Any], cache: dict[str, Any], xp: Any) -> Any:
        if name in cache:
            return cache[name]
        q = self.by_name[name]
        if not q.terms:
            v = values[name]
        else:
            v = None
            for term, coef in q.terms:
                t = values[term]
                t = t if coef == 1.0 else (-t if coef == -1.0 else coef * t)
                v = t if v is None else v + t
        cache[name] = v
        return v

    # -- inverse -------------------------------------------------------------------------
    def _readout_plan(
        self, model: str, r: Readout
    ) -> tuple[Literal["direct", "block"], Any, Scale]:
        """How ``model`` gives back ``r``.

        One column times its scale (``direct``), or the reduction of scaled components
        (``block``: a list of (coef, columns)).
        """
        where = f"readout {r.key!r} of observation model {model!r}"
        lo, hi = self._span(r.quantity, r.components, where)
        blocks = self._layout[model]
        for b in blocks:
            f = b.feature
            if f.quantity == r.quantity and b.span == (lo, hi) and f.reduce == r.reduce:
                if f.reduce != "none" or hi - lo == 1:
                    return "direct", b.start, f.scale
        q = self.by_name[r.quantity]
        options = [((q.name, 1.0),)] + ([q.terms] if q.terms else [])
        why = ""
        for terms in options:  # the quantity's own components, else those of its terms
            try:
                return "block", *self._components(blocks, terms, lo, hi, where)
            except ValueError as e:
                why = why or str(e)
        raise ValueError(why)

    @staticmethod
    def _components(
        blocks: Sequence[_Block], terms: Sequence[tuple[str, float]], lo: int, hi: int, where: str
    ) -> tuple[list[tuple[float, list[int]]], Scale]:
        """Observation columns of components lo..hi-1 of every term, and their one scale."""
        parts, scales = [], set()
        for name, coef in terms:
            cols = []
            for j in range(lo, hi):
                hit = [
                    (b.start + j - b.span[0], b.feature.scale)
                    for b in blocks
                    if b.feature.quantity == name
                    and b.feature.reduce == "none"
                    and b.span[0] <= j < b.span[1]
                ]
                if not hit:
                    raise ValueError(
                        f"{where}: component {j} of {name!r} is not observed; add a feature "
                        "that observes it or drop the readout"
                    )
                cols.append(hit[0][0])
                scales.add(hit[0][1])
            parts.append((coef, cols))
        if len(scales) != 1:
            raise ValueError(f"{where}: the components it needs have different scales {scales}")
        return parts, scales.pop()

    def readout_matrix(
        self, model: str, key: str, params: Any
    ) -> tuple[NDArray[np.float64], str, float]:
        """Readout ``key`` of ``model`` as plain arrays: ``reduce(M @ obs) * scale``.

        Returns ``(M (k, dim), reduce, scale)`` with ``reduce`` one of ``none``, ``norm``,
        ``max_abs``: what :meth:`invert` computes, for code that cannot import opsrl (the
        onboard shield of ``opsrl export``).
        """
        r = next((r for r in self.readouts if r.key == key), None)
        if r is None:
            raise KeyError(f"no readout {key!r}; readouts: {[x.key for x in self.readouts]}")
        kind, where, scale = self._readout_plan(model, r)
        dim = self.dims[model]
        if kind == "direct":
            m = np.zeros((1, dim))
            m[0, where] = 1.0
            return m, "none", resolve_scale(scale, params)
        m = np.zeros((len(where[0][1]), dim))
        for coef, cols in where:
            for j, c in enumerate(cols):
                m[j, c] += coef
        return m, r.reduce, resolve_scale(scale, params)

    def invert(self, obs: Any, model: str, params: Any) -> dict[str, NDArray[np.float64]]:
        """The readouts' summary keys recovered from an observation batch (N, dim).

        In the quantities' units (numpy, float64).
        """
        o = np.asarray(obs, dtype=float)
        out: dict[str, NDArray[np.float64]] = {}
        for r in self.readouts:
            kind, where, scale = self._readout_plan(model, r)
            s = resolve_scale(scale, params)
            if kind == "direct":
                out[r.key] = o[:, where] * s
                continue
            v: Any = None
            for coef, cols in where:
                t = o[:, cols]
                t = t if coef == 1.0 else (-t if coef == -1.0 else coef * t)
                v = t if v is None else v + t
            if r.reduce == "norm":
                v = np.sqrt(np.sum(v * v, axis=1))
            elif r.reduce == "max_abs":
                v = np.max(np.abs(v), axis=1)
            else:
                v = v[:, 0] if v.shape[1] == 1 else v
            out[r.key] = v * s
        return out
