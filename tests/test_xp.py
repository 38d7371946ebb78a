"""opsrl.xp: the jax namespace's process settings."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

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
import os, sys
import opsrl.xp as xp
real = xp._cpu_backend_with_threads
def spy(jax, n):  # jax's CPU backend starts: the thread count is decided, stop before compiling
    real(jax, n)
    print("started", [n], flush=True)
    os._exit(0)
xp._cpu_backend_with_threads = spy
from opsrl.cli import main
cfg, out = sys.argv[1], sys.argv[2]
rc = main(["train", "--trainer", "jax", "--no-progress", "--config", cfg, "--out", out])
print("never started jax", rc)
"""


def _train_until_jax(snippet: str, tmp_path: Path, env: dict[str, str]) -> str:
    """The last stdout line of ``snippet`` run on a tiny `opsrl train --trainer jax` config."""
    cfg = tmp_path / "small.yaml"
    cfg.write_text("n_envs: 4\nn_steps: 8\nn_minibatches: 1\nn_epochs: 1\ntimesteps: 32\n"
                   "task_params: {integrator_dt_s: 300.0}\n")  # fmt: skip
    out = subprocess.run(
        [sys.executable, "-c", snippet, str(cfg), str(tmp_path / "run")],
        env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.strip().splitlines()[-1]


@pytest.mark.parametrize(("given", "want"), [(None, 1), ("2", 2)])
def test_train_jax_starts_xla_with_one_thread_unless_the_user_chose(tmp_path, given, want):
    """`opsrl train --trainer jax` sets OPSRL_XLA_CPU_THREADS=1 before jax's first use; a
    user's value is kept."""
    pytest.importorskip("jax")
    env = {k: v for k, v in os.environ.items() if k != "OPSRL_XLA_CPU_THREADS"}
    if given is not None:
        env["OPSRL_XLA_CPU_THREADS"] = given
    assert _train_until_jax(CLI_SNIPPET, tmp_path, env) == f"started [{want}]"


ISA_SNIPPET = """
import os, sys
import opsrl.cli as cli
def spy(*a, **k):  # where the trainer is about to start jax: record, stop before compiling
    print("jax" in sys.modules, repr(os.environ.get("XLA_FLAGS")), flush=True)
    os._exit(0)
cli._train = spy
cfg, out = sys.argv[1], sys.argv[2]
rc = cli.main(["train", "--trainer", "jax", "--no-progress", "--config", cfg, "--out", out])
print("never reached the trainer", rc)
"""


@pytest.mark.parametrize(
    ("given", "want"),
    [
        ({}, "--xla_cpu_max_isa=AVX2"),
        ({"OPSRL_XLA_CPU_MAX_ISA": "SSE4_2"}, "--xla_cpu_max_isa=SSE4_2"),
        ({"OPSRL_XLA_CPU_MAX_ISA": ""}, None),
        ({"XLA_FLAGS": "--xla_cpu_max_isa=AVX"}, "--xla_cpu_max_isa=AVX"),
        (
            {"XLA_FLAGS": "--xla_cpu_enable_fast_math=false"},
            "--xla_cpu_enable_fast_math=false --xla_cpu_max_isa=AVX2",
        ),
    ],
)
def test_train_jax_caps_xla_isa_before_jax_starts_unless_the_user_chose(tmp_path, given, want):
    """`opsrl train` caps XLA:CPU at AVX2 in XLA_FLAGS before its first jax use; a user's
    --xla_cpu_max_isa or OPSRL_XLA_CPU_MAX_ISA wins, OPSRL_XLA_CPU_MAX_ISA="" sets no cap, and
    the user's other XLA flags are kept."""
    pytest.importorskip("jax")
    env = {k: v for k, v in os.environ.items() if k not in ("OPSRL_XLA_CPU_MAX_ISA", "XLA_FLAGS")}
    env.update(given, OPSRL_JAX_CACHE="")
    assert _train_until_jax(ISA_SNIPPET, tmp_path, env) == f"False {want!r}"


def test_isa_cap_leaves_xla_flags_alone_where_jax_has_started():
    """An in-process `main()` after this process started jax: the cap could no longer apply
    here, so XLA_FLAGS stay as they were (child processes compute like their parent)."""
    pytest.importorskip("jax")
    code = (
        "import os\nfrom opsrl import cli\nfrom opsrl.xp import jax_numpy\n"
        "cli._xla_cpu_isa_default()\nbefore = os.environ.get('XLA_FLAGS')\n"
        "os.environ.pop('XLA_FLAGS')\njax_numpy().ones(1)\ncli._xla_cpu_isa_default()\n"
        "print(repr(before), repr(os.environ.get('XLA_FLAGS')))\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("OPSRL_XLA_CPU_MAX_ISA", "XLA_FLAGS")}
    env.update(OPSRL_JAX_CACHE="", OPSRL_XLA_CPU_THREADS="")
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "'--xla_cpu_max_isa=AVX2' None"


@pytest.mark.parametrize(
    ("given", "torch_first", "want"),
    [(None, False, "AVX2"), ("AUTO", False, "AUTO"), (None, True, None)],
)
def test_mkl_cbwr_is_pinned_before_torch_loads_unless_the_user_chose(given, torch_first, want):
    """The CLI's MKL_CBWR default: AVX2 before torch is imported, a user's value kept, and
    nothing changed once torch (hence MKL) is loaded."""
    code = (
        "import os\n" + ("import torch\n" if torch_first else "") + "from opsrl import cli\n"
        "cli._mkl_cbwr_default()\nprint(repr(os.environ.get('MKL_CBWR')))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "MKL_CBWR"}
    if given is not None:
        env["MKL_CBWR"] = given
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == repr(want)
