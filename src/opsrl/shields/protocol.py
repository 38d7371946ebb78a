"""The shield protocol the environments depend on (and nothing else of the shields).

:class:`opsrl.envs.core.BatchCore` applies any object with these two methods before the
backend steps: post-posed filtering (paper Fig. 2) and preemptive action masks.
:class:`opsrl.shields.synthesis.Shield` implements it; so can a user's shield.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

__all__ = ["RuntimeShield"]


class RuntimeShield(Protocol):
    """A memoryless runtime shield over the state summary of a batch of N spacecraft."""

    def filter(
        self, summary: Mapping[str, Any], actions: NDArray[np.int64]
    ) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        """The modes to run (N,) and whether each was replaced (N,)."""
        ...

    def mask(self, summary: Mapping[str, Any]) -> NDArray[np.bool_]:
        """Allowed modes (N, A) in the current state."""
        ...
