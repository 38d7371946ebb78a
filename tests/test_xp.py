"""opsrl.xp: the jax namespace's process settings."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

SNIPPET = """
import os
from pathlib import Path
allowed = os.sched_getaffinity(0)
from opsrl.xp import jax_numpy
jnp = jax_numpy()
assert float(jnp.sum(jnp.arange(4.0))) == 6.0
masks = {t.name: os.sched_getaffinity(int(t.name)) for t in Path("/proc/self/task").iterdir()}
assert len(masks) > 1, masks  # XLA's threads started
assert all(m == allowed for m in masks.values()), (allowed, masks)
print("ok")
"""


@pytest.mark.skipif(
    not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2,
    reason="needs Linux and two CPUs",
)
def test_one_xla_cpu_thread_leaves_no_thread_pinned():
    pytest.importorskip("jax")
    env = {**os.environ, "OPSRL_XLA_CPU_THREADS": "1", "OPSRL_JAX_CACHE": ""}
    out = subprocess.run(
        [sys.executable, "-c", SNIPPET], env=env, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().endswith("ok")
