"""The LEO surrogate kernel called by XLA (opsrl.agents.leo_ffi) and by jax.pure_callback.

Reference: :func:`opsrl.tasks.leo.surrogate_kernel.step` on numpy arrays, the path of the
Gymnasium environments. The custom call runs the same compiled kernel on XLA's buffers, so its
results must be bit-identical; through pure_callback the kernel gets read-only host copies
and agrees to ~1e-12 relative (measured: 2 of 36 angular rates differ in the last digits).
The jitted trainer with one call path against the other. No timings here.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest

from opsrl.agents import jax_ppo
from opsrl.config import TrainConfig
from opsrl.tasks.leo import ffi as leo_ffi
from opsrl.tasks.leo import functional as jax_envs
from opsrl.tasks.leo import surrogate, surrogate_kernel
from opsrl.tasks.leo.params import LEOParams
from opsrl.xp import jax_numpy

jnp = jax_numpy()
import jax  # noqa: E402  (after jax_numpy() enabled float64)


@pytest.fixture(scope="module")
def leo() -> tuple[LEOParams, surrogate.SurrogateConstants, surrogate.SurrogateState]:
    """12 random ICs, one decision in (so rates, charge and u_last are no longer the IC's)."""
    p, consts = LEOParams(), surrogate.SurrogateConstants.load()
    rng = np.random.default_rng(3)
    st = surrogate.initial_state([p.sample(rng) for _ in range(12)], p, consts)
    st = surrogate_kernel.step(st, rng.integers(0, 3, 12), p, consts)[0]
    return p, consts, st


def _to_jax(st: surrogate.SurrogateState) -> surrogate.SurrogateState:
    return surrogate.SurrogateState(*(jnp.asarray(a) for a in st))


def _assert_same(got: tuple, want: tuple, exact: bool = True) -> None:
    (gs, gr, gf), (ws, wr, wf, _) = got, want
    tol = {"rtol": 0.0, "atol": 0.0} if exact else {"rtol": 1e-11, "atol": 1e-15}
    for name, a, b in zip(surrogate.SurrogateState._fields, gs, ws, strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), err_msg=name, **tol)
    np.testing.assert_allclose(np.asarray(gr), wr, **tol)
    np.testing.assert_array_equal(np.asarray(gf), wf)
    assert np.asarray(gf).dtype == np.int64 and np.asarray(gr).dtype == np.float64


@pytest.mark.parametrize("call", ["ffi", "callback"])
def test_kernel_in_jit_equals_the_numpy_kernel(leo, call):
    p, consts, st = leo
    make = leo_ffi.make_advance if call == "ffi" else jax_envs._kernel_callback
    advance = jax.jit(make(p, consts))
    for modes in (np.array([0, 1, 2] * 4), np.full(12, 2), np.zeros(12, int)):
        _assert_same(advance(_to_jax(st), jnp.asarray(modes, jnp.int32)),
                     surrogate_kernel.step(st, modes, p, consts), exact=call == "ffi")  # fmt: skip


@pytest.mark.parametrize("call", ["ffi", "callback"])
def test_kernel_under_vmap_runs_each_row_as_its_own_batch(leo, call):
    """Seeds are vmapped: row k of a (3, 4) batch must equal the kernel on row k alone
    (catches a wrong flattening order or a constant read from the wrong copy)."""
    p, consts, st = leo
    make = leo_ffi.make_advance if call == "ffi" else jax_envs._kernel_callback
    rows = jax.tree_util.tree_map(lambda a: jnp.asarray(a).reshape(3, 4, *a.shape[1:]), st)
    modes = np.array([[0, 1, 2, 0], [2, 2, 1, 1], [1, 0, 0, 2]])
    new, reward, failure = jax.jit(jax.vmap(make(p, consts)))(rows, jnp.asarray(modes))
    for k in range(3):
        one = surrogate.SurrogateState(*(np.asarray(a)[4 * k : 4 * k + 4] for a in st))
        got = (surrogate.SurrogateState(*(a[k] for a in new)), reward[k], failure[k])
        _assert_same(got, surrogate_kernel.step(one, modes[k], p, consts), call == "ffi")


@pytest.mark.parametrize("shape", [(1, 12), (12, 1), (2, 6), (4, 3)])
def test_vmapped_batches_give_each_spacecraft_the_same_bits(leo, shape):
    """Any vmapped layout of the 12 spacecraft (rows of a batch, as the trainer vmaps seeds)
    gives each the numpy kernel's bits on all 12 at once and on it alone (the kernel's results
    do not depend on the batch, issue 20)."""
    p, consts, st = leo
    modes = np.array([0, 1, 2, 2, 1, 0, 1, 1, 0, 2, 0, 2])
    rows = jax.tree_util.tree_map(lambda a: jnp.asarray(a).reshape(*shape, *a.shape[1:]), st)
    new, reward, failure = jax.jit(jax.vmap(leo_ffi.make_advance(p, consts)))(
        rows, jnp.asarray(modes.reshape(shape)))  # fmt: skip
    flat = (surrogate.SurrogateState(*(np.asarray(a).reshape(12, *a.shape[2:]) for a in new)),
            np.asarray(reward).reshape(12), np.asarray(failure).reshape(12))  # fmt: skip
    _assert_same(flat, surrogate_kernel.step(st, modes, p, consts))
    for i in (0, 5, 11):
        one = surrogate.SurrogateState(*(np.asarray(a)[i : i + 1] for a in st))
        got = (surrogate.SurrogateState(*(a[i : i + 1] for a in flat[0])), flat[1][i : i + 1],
               flat[2][i : i + 1])  # fmt: skip
        _assert_same(got, surrogate_kernel.step(one, modes[i : i + 1], p, consts))


def test_ffi_kernel_follows_task_params(leo):
    """The kernel's constants are arguments: a parameter override changes the result, as in
    the numpy kernel (one registered target, any parameter set)."""
    p, consts, st = leo
    heavy = p.replace(load_w=p.load_w + 40.0)
    modes = np.array([0, 1, 2] * 4)
    got = jax.jit(leo_ffi.make_advance(heavy, consts))(_to_jax(st), jnp.asarray(modes))
    _assert_same(got, surrogate_kernel.step(st, modes, heavy, consts))
    base = surrogate_kernel.step(st, modes, p, consts)[0]
    assert not np.array_equal(np.asarray(got[0].stored_charge_wh), base.stored_charge_wh)


@pytest.mark.slow  # the default run keeps the env-level equality of both kernel calls
def test_trainer_is_identical_through_either_kernel_call(monkeypatch):
    """Two PPO updates (2 seeds) give the same policies (float32, to 1e-6) and
    training returns whether XLA calls the kernel or a pure_callback does: the call path
    changes speed only."""
    cfg = TrainConfig(task="leo", timesteps=2 * 24 * 8, n_steps=8,
                      checkpoint_every=0, trainer="jax")  # fmt: skip
    results, params = {}, {}
    for call in ("ffi", "callback"):
        monkeypatch.setattr(jax_envs, "LEO_KERNEL_CALL", call)
        with tempfile.TemporaryDirectory() as d:
            results[call] = jax_ppo.train(cfg, Path(d) / "r", seeds=[0, 1], progress=False)
            params[call] = [
                jax_ppo.load_policy_params(Path(d) / "r" / f"seed_{s}" / jax_ppo.POLICY_FILE)
                for s in (0, 1)
            ]
    for a, b in zip(params["ffi"], params["callback"], strict=True):
        assert a.keys() == b.keys()
        for k in a:
            np.testing.assert_allclose(a[k], b[k], rtol=1e-6, atol=1e-7, err_msg=k)
    ra, rb = ([r["final_train_reward"] for r in results[c]["members"]] for c in results)
    assert ra == rb and results["ffi"]["num_timesteps"] == 2 * 24 * 8


def test_call_frame_layout_is_the_pinned_jaxlibs():
    """leo_ffi reads XLA's call frame at fixed offsets (XLA FFI API 0.3): the jaxlib headers
    must still declare that version and those structs (a jaxlib bump must re-check them)."""
    import re

    import jaxlib

    header = Path(jaxlib.__file__).parent / "include" / "xla" / "ffi" / "api" / "c_api.h"
    if not header.exists():
        pytest.skip("this jaxlib ships no FFI headers")
    text = header.read_text()
    major = int(re.search(r"#define XLA_FFI_API_MAJOR (\d+)", text).group(1))
    minor = int(re.search(r"#define XLA_FFI_API_MINOR (\d+)", text).group(1))
    assert (major, minor) == leo_ffi.FFI_API
    frame = re.search(r"struct XLA_FFI_CallFrame \{(.*?)\};", text, re.S).group(1)
    fields = re.findall(r"^\s*[\w* ]+?\b(\w+);", frame, re.M)
    assert fields == ["struct_size", "extension_start", "api", "ctx", "stage", "args", "rets",
                      "attrs", "future"]  # fmt: skip
    for name, last in (("Args", "args"), ("Rets", "rets")):
        body = re.search(rf"struct XLA_FFI_{name} \{{(.*?)\}};", text, re.S).group(1)
        assert re.findall(r"^\s*[\w* ]+?\b(\w+);", body, re.M) == [
            "struct_size", "extension_start", "size", "types", last]  # fmt: skip
    buf = re.search(r"struct XLA_FFI_Buffer \{(.*?)\};", text, re.S).group(1)
    assert re.findall(r"^\s*[\w* ]+?\b(\w+);", buf, re.M) == [
        "struct_size", "extension_start", "dtype", "data", "rank", "dims"]  # fmt: skip
