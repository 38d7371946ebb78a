"""The LEO surrogate's numba kernel as an XLA custom call (typed FFI), for the jitted trainer.

:func:`opsrl.tasks.leo.surrogate_kernel.kernel` computes one decision (paper Eqs. 17-18 on the
surrogate) for a batch of spacecraft. The jitted PPO trainer (:mod:`opsrl.agents.jax_ppo`)
steps its environments inside ``lax.scan``; this module lets XLA call the compiled kernel
directly, as a foreign function (``jax.ffi.ffi_call``), without Python or the GIL: a numba
``cfunc`` with XLA's C calling convention (``XLA_FFI_Handler``: one ``XLA_FFI_CallFrame*``
in, a null ``XLA_FFI_Error*`` out) reads the argument and result buffers from the call frame
and runs the kernel on them in place. ``jax.pure_callback``
(:func:`.functional._kernel_callback`, kept for non-CPU backends) costs ~0.4 ms a call on
this machine class under load, even for a no-op, against 0.04-0.4 ms of kernel work for the
24 environments of the Table 3 configuration (settled to random modes); the custom call
costs ~1 us. At one seed the callback, not the dynamics, bounded the LEO trainer (3-4x
slower, bench/jax_ppo_throughput.py).

Interface (:func:`make_advance`): ``advance(state, modes) -> (state, reward, failure)`` with
the :class:`~opsrl.tasks.leo.surrogate.SurrogateState` fields float64 (N, ...) and ``modes``
integer (N,); the kernel's constants (:func:`surrogate_kernel._constants`) are passed as
arguments too, so one registered target serves every parameter set. Under ``vmap``
(``vmap_method="broadcast_all"``) every argument gets the batch dimensions in front, the
state is read as one flat batch of prod(batch) x N spacecraft and the constants from their
first copy. ``elements`` never change during a decision: they pass through in JAX.

The call-frame layout is that of ``xla/ffi/api/c_api.h`` (XLA FFI API 0.3, shipped with the
pinned jaxlib, on a 64-bit target): byte offsets in :data:`_CF_*` and :data:`_BUF_*`. XLA
queries a handler's metadata (API version) through the same entry point with a metadata
extension in the call frame; :func:`_handle` answers it as ``ffi::Ffi`` does.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numba import types as nt
from numba.extending import intrinsic

from opsrl.tasks.leo import kernel_cache, surrogate, surrogate_kernel

TARGET = "opsrl_leo_surrogate_kernel"
FFI_API = (0, 3)  # XLA_FFI_API_MAJOR, XLA_FFI_API_MINOR of the headers this layout is from
# XLA_FFI_CallFrame as int64 words: [1] extension_start, [4] stage (int32), args at word 5
# (struct_size, extension_start, size, types, args), rets at word 10 (same layout).
_CF_WORDS = 21
_CF_EXT, _CF_NARGS, _CF_ARGS, _CF_NRETS, _CF_RETS = 1, 7, 9, 12, 14
# XLA_FFI_Buffer as int64 words: [3] data, [4] rank, [5] dims.
_BUF_DATA, _BUF_RANK, _BUF_DIMS = 3, 4, 5
_EXT_METADATA = 1  # XLA_FFI_Extension_Metadata
# Results, in this order: surrogate_kernel.OUT_FIELDS then INFO_KEYS.
_TRAILING = {"quat_bn": (4,), "omega_bn_rad_s": (3,), "h_total_n_nms": (3,),
             "sigma_br_nadir": (3,), "wheel_speed_rpm": (3,), "u_last": (3,)}  # fmt: skip


def _ptr_typing(typingctx: Any, addr: Any) -> Any:
    """``_ptr(addr)``: an int64 address as ``void*`` (a numba intrinsic: LLVM inttoptr)."""

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        return builder.inttoptr(args[0], context.get_value_type(nt.voidptr))

    return nt.voidptr(nt.int64), codegen


_ptr: Any = intrinsic(_ptr_typing)


@numba.njit(cache=True, inline="always")
def _words(addr: int, n: int) -> Any:
    return numba.carray(_ptr(addr), (n,), dtype=np.int64)


@numba.njit(cache=True, inline="always")
def _buffer(table: Any, k: int) -> tuple[int, Any]:
    """(data address, dims) of the k-th XLA_FFI_Buffer of an args/rets pointer table."""
    b = _words(table[k], 6)
    return b[_BUF_DATA], _words(b[_BUF_DIMS], b[_BUF_RANK])


@numba.njit(cache=True, inline="always")
def _f1(table: Any, k: int, n: int) -> Any:
    return numba.carray(_ptr(_buffer(table, k)[0]), (n,), dtype=np.float64)


@numba.njit(cache=True, inline="always")
def _f2(table: Any, k: int, n: int, m: int) -> Any:
    return numba.carray(_ptr(_buffer(table, k)[0]), (n, m), dtype=np.float64)


@numba.njit(cache=True, inline="always")
def _i1(table: Any, k: int, n: int) -> Any:
    return numba.carray(_ptr(_buffer(table, k)[0]), (n,), dtype=np.int64)


@numba.njit(cache=True, inline="always")
def _const1(table: Any, k: int) -> Any:
    """A constant's first copy (rank 1): its last dimension."""
    addr, dims = _buffer(table, k)
    return numba.carray(_ptr(addr), (dims[len(dims) - 1],), dtype=np.float64)


@numba.njit(cache=True, inline="always")
def _answer_metadata(ext: int) -> None:
    """Fill the XLA_FFI_Metadata of a metadata query (api_version 0.3, no traits, no state)."""
    md = _words(_words(ext, 4)[3], 6)  # XLA_FFI_Metadata_Extension.metadata
    md[1] = 24  # api_version.struct_size (XLA_FFI_Api_Version_STRUCT_SIZE)
    md[2] = 0  # api_version.extension_start
    v = numba.carray(_ptr(_words(ext, 4)[3] + 24), (3,), dtype=np.int32)
    v[0], v[1], v[2] = FFI_API[0], FFI_API[1], 0  # major, minor, traits
    md[5] = 0  # state_type_id: XLA_FFI_UNKNOWN_TYPE_ID


def _kernel_stamp() -> str:
    """SHA-256 of the kernel's sources (surrogate_kernel.py, surrogate.py).

    numba's disk cache of a function is invalidated by changes to its own file only, not to
    the functions it calls, so a cached handler would keep running an edited kernel's old
    code. Its cache key does hash a function's closure variables: :func:`_make_handler`
    closes over this stamp.
    """
    h = hashlib.sha256()
    for mod in (surrogate_kernel, surrogate):
        h.update(Path(str(mod.__file__)).read_bytes())
    return h.hexdigest()


def _make_handler(stamp: str) -> Any:
    """The compiled ``XLA_FFI_Handler`` (cached on disk per kernel source, see above)."""

    def handler(frame: Any) -> Any:  # pragma: no cover - runs inside XLA (tested via JAX)
        """XLA_FFI_Handler: the kernel on the call frame's buffers (module docstring)."""
        _ = stamp  # a closure variable: part of numba's cache key
        return _handle(frame)

    # numba.cfunc(sig, cache=True)(handler), in its steps, so that a first compile (~1 min on a
    # fresh install) is announced before it starts
    from numba.core import sigutils
    from numba.core.ccallback import CFunc

    cf = CFunc(handler, sigutils.normalize_signature(nt.voidptr(nt.voidptr)), {}, {})
    cf.enable_caching()
    kernel_cache.notice(kernel_cache.cfunc_cached(cf))
    cf.compile()
    return cf


@numba.njit(cache=True, inline="always")
def _aligned_work() -> Any:
    """The kernel's work array, 64-byte aligned as :func:`surrogate_kernel._work` makes it."""
    size = surrogate_kernel.N_ROWS * surrogate_kernel.C
    buf = np.empty(size + 8)
    a = -(buf.ctypes.data // 8) % 8
    return buf[a : a + size]


@numba.njit(cache=True, inline="always")
def _handle(frame: Any) -> Any:  # pragma: no cover - runs inside XLA (tested through JAX)
    cf = numba.carray(frame, (_CF_WORDS,), dtype=np.int64)
    if cf[_CF_EXT] != 0:
        ext_type = numba.carray(_ptr(cf[_CF_EXT] + 8), (1,), dtype=np.int32)[0]
        if ext_type == _EXT_METADATA:
            _answer_metadata(cf[_CF_EXT])
        return _ptr(0)
    a = _words(cf[_CF_ARGS], cf[_CF_NARGS])
    r = _words(cf[_CF_RETS], cf[_CF_NRETS])
    n = 1
    for d in _buffer(a, 0)[1]:  # time_s: (batch..., N)
        n *= d
    st = (_f1(a, 0, n), _f2(a, 1, n, 6), _f2(a, 2, n, 4), _f2(a, 3, n, 3), _f2(a, 4, n, 3),
          _f1(a, 5, n), _f2(a, 6, n, 3), _i1(a, 7, n), _f2(a, 8, n, 3))  # fmt: skip
    out = (_f1(r, 0, n), _f2(r, 1, n, 4), _f2(r, 2, n, 3), _f2(r, 3, n, 3), _f1(r, 4, n),
           _f2(r, 5, n, 3), _f2(r, 6, n, 3), _f1(r, 7, n), _f1(r, 8, n), _i1(r, 9, n),
           _f2(r, 10, n, 3))  # fmt: skip
    info = (_f1(r, 11, n), _f1(r, 12, n), _f1(r, 13, n), _f1(r, 14, n), _f1(r, 15, n),
            _f1(r, 16, n))  # fmt: skip
    times = _const1(a, 14)
    k1 = times.shape[0]
    nk = _buffer(a, 15)[1][len(_buffer(a, 15)[1]) - 1]
    alpha = numba.carray(_ptr(_buffer(a, 15)[0]), (k1, nk), dtype=np.float64)
    beta = numba.carray(_ptr(_buffer(a, 16)[0]), (k1, nk), dtype=np.float64)
    n_ode = numba.carray(_ptr(_buffer(a, 20)[0]), (1,), dtype=np.int64)[0]
    surrogate_kernel.kernel(
        st, out, info, _aligned_work(), _const1(a, 9), _const1(a, 10), _const1(a, 11),
        _const1(a, 12), _const1(a, 13), times, alpha, beta, _const1(a, 17), _const1(a, 18),
        _const1(a, 19), n_ode,
    )  # fmt: skip
    return _ptr(0)


_HANDLERS: list[Any] = []


@functools.cache
def register() -> str:
    """Register the compiled (or disk-cached) handler with XLA:CPU once; the target name."""
    import jax

    with surrogate_kernel._vectorising_compile():  # the kernel's stages vectorise only so
        handler = _make_handler(_kernel_stamp())
    _HANDLERS.append(handler)  # the machine code must outlive every program that calls it
    jax.ffi.register_ffi_target(TARGET, jax.ffi.pycapsule(handler.ctypes), platform="cpu")
    return TARGET


def make_advance(params: Any, consts: Any) -> Callable[[Any, Any], tuple[Any, Any, Any]]:
    """``advance(state, modes) -> (state, reward, failure)`` of the kernel, traceable by JAX.

    Same numbers as :func:`surrogate_kernel.step` (it runs the same compiled kernel); reward
    float64, failure int64 (N,).
    """
    import jax
    import jax.numpy as jnp

    surrogate_kernel.check_supported(params)
    kin = surrogate_kernel._constants(params, consts)
    target = register()
    # The constants as float64 arrays, then n_ode (args 9-20 of _handle).
    const = [np.asarray(v, np.float64) for v in kin[:-1]] + [np.array([kin.n_ode], np.int64)]

    def advance(s: Any, modes: Any) -> tuple[Any, Any, Any]:
        lead = tuple(modes.shape)
        shapes = [
            jax.ShapeDtypeStruct(lead + _TRAILING.get(f, ()), jnp.float64)
            for f in surrogate_kernel.OUT_FIELDS
        ]
        failure_slot = surrogate_kernel.O_FAILURE
        shapes[failure_slot] = jax.ShapeDtypeStruct(lead, jnp.int64)
        shapes += [jax.ShapeDtypeStruct(lead, jnp.float64)] * len(surrogate_kernel.INFO_KEYS)
        fields = (s.time_s, s.elements, s.quat_bn, s.omega_bn_rad_s, s.h_total_n_nms,
                  s.stored_charge_wh, s.wheel_speed_rpm)  # fmt: skip
        f8 = [jnp.asarray(x, jnp.float64) for x in fields]
        call = jax.ffi.ffi_call(target, shapes, vmap_method="broadcast_all")
        res = call(*f8, jnp.asarray(modes, jnp.int64), jnp.asarray(s.u_last, jnp.float64),
                   *(jnp.asarray(c) for c in const))  # fmt: skip
        o = dict(zip(surrogate_kernel.OUT_FIELDS, res, strict=False))
        new = surrogate.SurrogateState(
            time_s=o["time_s"],
            elements=s.elements,
            quat_bn=o["quat_bn"],
            omega_bn_rad_s=o["omega_bn_rad_s"],
            h_total_n_nms=o["h_total_n_nms"],
            stored_charge_wh=o["stored_charge_wh"],
            wheel_speed_rpm=o["wheel_speed_rpm"],
            sigma_br_nadir=o["sigma_br_nadir"],
            eclipse=o["eclipse"],
            u_last=o["u_last"],
        )
        return new, o["reward"], o["failure"]

    return advance
