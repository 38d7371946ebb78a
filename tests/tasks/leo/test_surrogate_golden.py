"""Today's surrogate outputs, recorded before the stage refactor (issue 8), and compared after.

``data/surrogate_golden.npz`` holds, for a fixed batch (the demonstration IC and 11 sampled
ones, seed 11) and 6 decisions of random modes, every state field, reward, failure code and
info entry after each decision, from the numpy reference, the numba kernel and the jitted JAX
program (each path against its own recording: they differ from each other at rounding level,
see test_surrogate_kernel.py). Regenerate only when the model is meant to change:
``PYTHONPATH=src python tests/tasks/leo/test_surrogate_golden.py``.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from opsrl.tasks.leo import surrogate as sur
from opsrl.tasks.leo.params import LEOParams

GOLDEN = Path(__file__).with_name("data") / "surrogate_golden.npz"
N_DECISIONS = 6
RTOL = 1e-12
# Absolute floor for entries that are zero or cancel (reward of non-science modes, dumped
# momentum outside desaturation, sub-1e-12 components of a rate or an MRP).
ATOL = 1e-13


def _batch() -> tuple[LEOParams, Any, list[np.ndarray]]:
    p = LEOParams()
    rng = np.random.default_rng(11)
    ics = [p.demonstration_ic()] + [p.sample(rng) for _ in range(11)]
    modes = [rng.integers(0, 3, len(ics)) for _ in range(N_DECISIONS)]
    return p, ics, modes


def _record(step: Any, to_np: Any = np.asarray) -> dict[str, np.ndarray]:
    """Run the batch through ``step(state, modes) -> (state, reward, failure, info)``."""
    p, ics, modes = _batch()
    consts = sur.SurrogateConstants.load()
    state = sur.initial_state(ics, p, consts)
    rows: dict[str, list[np.ndarray]] = {}
    for m in modes:
        state, reward, failure, info = step(state, m, p, consts)
        items = {**state._asdict(), "reward": reward, "failure": failure,
                 **{f"info_{k}": v for k, v in info.items()}}  # fmt: skip
        for key, value in items.items():
            rows.setdefault(key, []).append(np.asarray(to_np(value)))
    return {k: np.stack(v) for k, v in rows.items()}


def _numpy_step(state, modes, p, consts):
    return sur.step(state, modes, p, consts, np)


def _kernel_step(state, modes, p, consts):
    from opsrl.tasks.leo import surrogate_kernel as sk

    return sk.step(state, modes, p, consts)


def _jax_recording() -> dict[str, np.ndarray] | None:
    from opsrl.xp import jax_numpy

    jnp = jax_numpy()
    if jnp is None:
        return None
    import jax

    p, _, _ = _batch()
    consts = sur.SurrogateConstants.load()
    f = jax.jit(functools.partial(sur.step, params=p, consts=consts, xp=jnp))

    def step(state, modes, p_, c_):
        state = jax.tree_util.tree_map(jnp.asarray, state)
        return f(state, jnp.asarray(modes))

    return _record(step)


def _compare(got: dict[str, np.ndarray], prefix: str) -> None:
    want = np.load(GOLDEN)
    keys = sorted(k[len(prefix) :] for k in want.files if k.startswith(prefix))
    assert sorted(got) == keys
    for key in keys:
        ref = want[prefix + key]
        if ref.dtype.kind == "i":
            np.testing.assert_array_equal(got[key], ref, err_msg=key)
        else:
            np.testing.assert_allclose(got[key], ref, rtol=RTOL, atol=ATOL, err_msg=key)


def test_numpy_reference_reproduces_the_recording() -> None:
    _compare(_record(_numpy_step), "numpy/")


def test_kernel_reproduces_the_recording() -> None:
    pytest.importorskip("numba")
    _compare(_record(_kernel_step), "numba/")


def test_jax_reproduces_the_recording() -> None:
    got = _jax_recording()
    if got is None:
        pytest.skip("jax not installed")
    _compare(got, "jax/")


if __name__ == "__main__":
    out: dict[str, np.ndarray] = {}
    for name, rec in (("numpy", _record(_numpy_step)), ("numba", _record(_kernel_step)),
                      ("jax", _jax_recording())):  # fmt: skip
        assert rec is not None, f"{name} is not available"
        out.update({f"{name}/{k}": v for k, v in rec.items()})
    GOLDEN.parent.mkdir(exist_ok=True)
    np.savez_compressed(GOLDEN, **out)
    print(f"wrote {GOLDEN} ({len(out)} arrays)")
