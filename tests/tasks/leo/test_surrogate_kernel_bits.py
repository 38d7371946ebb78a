"""The compiled kernel's results are the same bits whatever the batch and the CPU target (issue 20).

Without fused multiply-adds (``surrogate_kernel.FASTMATH`` empty) every operation is one IEEE
float64 operation, so a spacecraft's results do not depend on the batch size, its position in
the batch (vector lanes, the scalar remainder of a loop, the slew's compaction, a chunk
boundary) or the instruction set numba compiles for. Checked here on 17 spacecraft a few
decisions into an episode: every batch of 1 to 17, a reversed batch and a batch of 17 copies
spanning chunks; and the kernel compiled for numba's generic x86-64 target
(``NUMBA_CPU_NAME=generic``: SSE2, no FMA, 2 lanes) in a subprocess with a fresh
``NUMBA_CACHE_DIR`` against this process's host-tuned build, by a digest of the outputs.
The subprocess compiles the kernel from scratch (49 s of CPU, 199 s wall on the shared
2-core machine at load 5, 2026-12-21): marked slow (run with ``-m slow``).

Run as a script it prints the digest, and the target's vector registers used
(``PYTHONPATH=src python tests/tasks/leo/test_surrogate_kernel_bits.py``).
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from opsrl.tasks.leo import surrogate as sur
from opsrl.tasks.leo.params import LEOParams

sk = pytest.importorskip("opsrl.tasks.leo.surrogate_kernel")
CONSTS = sur.SurrogateConstants.load()
N = 17
DECISIONS = 3


def _inputs() -> tuple[LEOParams, sur.SurrogateState, list[np.ndarray]]:
    """17 spacecraft two decisions into an episode (numpy reference), and 3 decisions' modes."""
    p = LEOParams()
    rng = np.random.default_rng(20)
    state = sur.initial_state([p.demonstration_ic()] + [p.sample(rng) for _ in range(N - 1)],
                              p, CONSTS)  # fmt: skip
    for _ in range(2):
        state, *_ = sur.step(state, rng.integers(0, 3, N), p, CONSTS, np)
    return p, state, [rng.integers(0, 3, N) for _ in range(DECISIONS)]


def _take(state: sur.SurrogateState, idx: np.ndarray) -> sur.SurrogateState:
    return sur.SurrogateState(*(np.asarray(a)[idx] for a in state))


def _run(p: LEOParams, state: sur.SurrogateState, modes: list[np.ndarray],
         idx: np.ndarray) -> list[np.ndarray]:  # fmt: skip
    """The kernel on spacecraft ``idx`` for every decision: per output a (decisions, n, ...)
    array (state fields, reward, failure, info)."""
    s, rows = _take(state, idx), []
    for m in modes:
        s, reward, failure, info = sk.step(s, m[idx], p, CONSTS)
        rows.append([*(np.asarray(a) for a in s), reward, failure, *info.values()])
    return [np.stack(col) for col in zip(*rows, strict=True)]


def _bits(a: np.ndarray) -> np.ndarray:
    """The raw bits (so -0.0 differs from 0.0 and a NaN equals itself)."""
    return np.ascontiguousarray(a).view(np.uint8)


def _assert_same_bits(got: list[np.ndarray], want: list[np.ndarray], what: str) -> None:
    for k, (a, b) in enumerate(zip(got, want, strict=True)):
        assert a.shape == b.shape, (what, k)
        np.testing.assert_array_equal(_bits(a), _bits(b), err_msg=f"{what}: output {k}")


@pytest.fixture(scope="module")
def whole():
    p, state, modes = _inputs()
    return p, state, modes, _run(p, state, modes, np.arange(N))


def test_every_batch_size_gives_each_spacecraft_the_same_bits(whole) -> None:
    p, state, modes, full = whole
    for n in range(1, N + 1):
        _assert_same_bits(_run(p, state, modes, np.arange(n)), [a[:, :n] for a in full],
                          f"first {n} of {N}")  # fmt: skip
    for i in range(N):  # each spacecraft alone
        _assert_same_bits(_run(p, state, modes, np.array([i])), [a[:, i : i + 1] for a in full],
                          f"spacecraft {i} alone")  # fmt: skip


def test_position_in_the_batch_and_chunks_do_not_change_the_bits(whole) -> None:
    p, state, modes, full = whole
    rev = np.arange(N)[::-1]
    _assert_same_bits(_run(p, state, modes, rev), [a[:, rev] for a in full], "reversed")
    # 5 copies (85 spacecraft): every spacecraft in several lanes, the remainder of a loop and
    # both chunks (CHUNK = 64)
    tiled = np.tile(np.arange(N), 5)
    assert len(tiled) > sk.CHUNK
    _assert_same_bits(_run(p, state, modes, tiled), [a[:, tiled] for a in full], "5 copies")


def _digest() -> dict[str, str]:
    """SHA-256 of every output of the fixed inputs, and of exp_neg / atan_pos on a grid."""
    import numba

    p, state, modes = _inputs()
    h = hashlib.sha256()
    for a in _run(p, state, modes, np.arange(N)):
        h.update(_bits(a).tobytes())

    @numba.njit
    def poly(x: np.ndarray) -> np.ndarray:
        out = np.empty(2 * x.shape[0])
        for i in range(x.shape[0]):
            out[i] = sk.exp_neg(-x[i])
            out[x.shape[0] + i] = sk.atan_pos(x[i])
        return out

    h.update(poly(np.linspace(0.0, 90.0, 10_001)).tobytes())
    asm = "".join(sk.kernel.inspect_asm().values()) if os.environ.get("NUMBA_CPU_NAME") else ""
    regs = sorted({r for r in ("xmm", "ymm", "zmm") if f"%{r}" in asm})
    return {"digest": h.hexdigest(), "cpu_name": str(numba.config.CPU_NAME),
            "registers": ",".join(regs)}  # fmt: skip


@pytest.mark.slow
def test_generic_x86_64_build_gives_the_host_builds_bits(tmp_path) -> None:
    """numba's generic x86-64 target (no AVX, no FMA) against this process's host build."""
    if os.uname().machine not in ("x86_64", "AMD64"):
        pytest.skip("the generic target compared is x86-64's")
    host = _digest()
    env = {**os.environ, "NUMBA_CPU_NAME": "generic", "NUMBA_CACHE_DIR": str(tmp_path)}
    src = Path(sk.__file__).parents[3]
    env["PYTHONPATH"] = os.pathsep.join([str(src), env.get("PYTHONPATH", "")])
    done = subprocess.run([sys.executable, __file__], env=env, capture_output=True, text=True,
                          timeout=900, check=True)  # fmt: skip
    generic = json.loads(done.stdout.strip().splitlines()[-1])
    assert generic["cpu_name"] == "generic"
    assert generic["registers"] == "xmm"  # really compiled for SSE2: no AVX registers
    assert generic["digest"] == host["digest"]


if __name__ == "__main__":
    print(json.dumps(_digest()))
