"""Safety abstraction: operational thresholds -> labelled discrete safety states (paper Fig. 3).

Each observed variable has ordered thresholds and one label per interval (Table 1: body rate
nominal/high at 0.05 rad/s; wheel speed nominal/alert/failure at 1000/1500 rpm; stored charge
failure/low/nominal at 0/5 Wh). A discrete state is one label per variable; every
combination holding a failure label is lumped into the single state ``fail`` (paper q8), so
the safety property is ``G !fail`` (Eq. 9).

Variables read a plain-data *summary* (``Backend.summary``), one array per key, so the same
abstraction classifies a single spacecraft or a batch. Summaries hold only quantities the
spacecraft knows on board (estimates, telemetry), never the unobservable truth.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

FAIL = "fail"


@dataclass(frozen=True)
class Variable:
    """One observed variable of the abstraction.

    Attributes:
        name: short name used in state names (``rate``, ``wheel``, ``charge``).
        key: summary key it reads (e.g. ``wheel_speed_max_rpm``).
        thresholds: ascending interval boundaries, in the key's units.
        labels: one label per interval (``len(thresholds) + 1``), lowest values first.
        failure: labels that mean failure (lumped into ``fail``).

    A value v falls in interval k = number of thresholds t with t < v, so a value exactly on a
    threshold belongs to the lower interval.
    """

    name: str
    key: str
    thresholds: tuple[float, ...]
    labels: tuple[str, ...]
    failure: frozenset[str] = frozenset()

    def __post_init__(self) -> None:
        if len(self.labels) != len(self.thresholds) + 1:
            raise ValueError(
                f"variable {self.name!r}: {len(self.thresholds)} thresholds need "
                f"{len(self.thresholds) + 1} labels, got {self.labels}"
            )
        if list(self.thresholds) != sorted(self.thresholds):
            raise ValueError(f"variable {self.name!r}: thresholds must ascend: {self.thresholds}")
        unknown = set(self.failure) - set(self.labels)
        if unknown:
            raise ValueError(f"variable {self.name!r}: failure labels {unknown} not in labels")

    def level(self, values: Any) -> NDArray[np.int64]:
        """Interval index of each value (N,): number of thresholds strictly below it."""
        v = np.asarray(values, dtype=float)
        return np.searchsorted(np.asarray(self.thresholds), v, side="left").astype(np.int64)


@dataclass(frozen=True)
class Abstraction:
    """Product of variables' labels, failure combinations lumped into ``fail`` (last state)."""

    variables: tuple[Variable, ...]

    @cached_property
    def _safe_levels(self) -> list[tuple[int, ...]]:
        ranges = [
            [k for k, lab in enumerate(v.labels) if lab not in v.failure] for v in self.variables
        ]
        return list(itertools.product(*ranges))

    @cached_property
    def state_names(self) -> tuple[str, ...]:
        """``var=label&...`` for every safe combination (first variable slowest), then ``fail``."""
        names = [
            "&".join(f"{v.name}={v.labels[k]}" for v, k in zip(self.variables, lv, strict=True))
            for lv in self._safe_levels
        ]
        return (*names, FAIL)

    @property
    def n_states(self) -> int:
        """Discrete states: the safe label combinations plus ``fail``."""
        return len(self.state_names)

    @property
    def fail_state(self) -> int:
        """Index of the lumped ``fail`` state (the last)."""
        return self.n_states - 1

    @cached_property
    def _lookup(self) -> NDArray[np.int64]:
        """Dense table: level tuple -> state index (fail for any failure level)."""
        shape = tuple(len(v.labels) for v in self.variables)
        table = np.full(shape, self.fail_state, dtype=np.int64)
        for i, lv in enumerate(self._safe_levels):
            table[lv] = i
        return table

    def levels_of(self, state: int) -> dict[str, str]:
        """Labels of a (non-fail) state by variable name."""
        if state == self.fail_state:
            return {v.name: FAIL for v in self.variables}
        lv = self._safe_levels[state]
        return {v.name: v.labels[k] for v, k in zip(self.variables, lv, strict=True)}

    def state_index(self, **labels: str) -> int:
        """Index of the state with the given label per variable (``fail`` if any fails)."""
        lv = []
        for v in self.variables:
            if v.name not in labels:
                raise ValueError(f"missing label for variable {v.name!r}")
            lv.append(v.labels.index(labels[v.name]))
        return int(self._lookup[tuple(lv)])

    def classify(self, summary: Mapping[str, Any]) -> NDArray[np.int64]:
        """Discrete state of each spacecraft in a batched summary (keys -> (N,) arrays)."""
        for v in self.variables:
            if v.key not in summary:
                raise KeyError(
                    f"summary lacks {v.key!r} needed by variable {v.name!r}; has {sorted(summary)}"
                )
        idx = tuple(v.level(summary[v.key]) for v in self.variables)
        return self._lookup[idx]

    def labels(self) -> dict[str, list[int]]:
        """Label -> states carrying it (``fail`` plus ``name=label`` atoms for specs)."""
        out: dict[str, list[int]] = {FAIL: [self.fail_state]}
        for i in range(self.n_states - 1):
            for name, lab in self.levels_of(i).items():
                out.setdefault(f"{name}_{lab}", []).append(i)
        return out
