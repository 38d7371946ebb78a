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


CLI_SNIPPET = """
import sys
import opsrl.xp as xp
calls = []
real = xp._cpu_backend_with_threads
xp._cpu_backend_with_threads = lambda jax, n: (calls.append(n), real(jax, n))
from opsrl.cli import main
cfg, out = sys.argv[1], sys.argv[2]
rc = main(["train", "--trainer", "jax", "--no-progress", "--config", cfg, "--out", out])
print(rc, calls)
"""


@pytest.mark.parametrize(("given", "want"), [(None, 1), ("2", 2)])
def test_train_jax_starts_xla_with_one_thread_unless_the_user_chose(tmp_path, given, want):
    """`opsrl train --trainer jax` sets OPSRL_XLA_CPU_THREADS=1 before jax's first use; a
    user's value is kept."""
    pytest.importorskip("jax")
    cfg = tmp_path / "small.yaml"
    cfg.write_text("n_envs: 4\nn_steps: 8\nn_minibatches: 1\nn_epochs: 1\ntimesteps: 32\n"
                   "task_params: {integrator_dt_s: 300.0}\n")  # fmt: skip
    env = {k: v for k, v in os.environ.items() if k != "OPSRL_XLA_CPU_THREADS"}
    if given is not None:
        env["OPSRL_XLA_CPU_THREADS"] = given
    out = subprocess.run(
        [sys.executable, "-c", CLI_SNIPPET, str(cfg), str(tmp_path / "run")],
        env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == f"0 [{want}]"
