"""The first LEO run of a fresh install says that it compiles the kernel; later runs do not."""

from __future__ import annotations

import importlib.util
import io
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from types import ModuleType

import pytest

from opsrl.tasks.leo.kernel_cache import (
    COMPILE_NOTICE,
    announce_compile,
    cfunc_cached,
    is_cached,
    notice,
)

SRC = textwrap.dedent(
    """
    import numba

    @numba.njit(cache=True)
    def twice(x):
        return 2 * x
    """
)


def _fresh_module(path: Path, name: str) -> ModuleType:
    """Import ``path`` as a new module (a new dispatcher, no code compiled in this process)."""
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_is_cached_follows_numbas_disk_cache(tmp_path: Path) -> None:
    """Not cached before the first call, cached (for that signature only) after it."""
    path = tmp_path / "numba_cache_probe.py"
    path.write_text(SRC)
    first = _fresh_module(path, "numba_cache_probe_a")
    assert is_cached(first.twice, (1.5,)) is False
    buf = io.StringIO()
    assert announce_compile(first.twice, (1.5,), buf) is True
    assert buf.getvalue() == COMPILE_NOTICE + "\n"
    assert first.twice(1.5) == 3.0  # compiles and writes the cache
    assert first.twice.stats.cache_misses  # numba agrees: it was a miss
    assert announce_compile(first.twice, (1.5,), buf) is False  # compiled in this process
    second = _fresh_module(path, "numba_cache_probe_b")
    assert not second.twice.signatures
    assert is_cached(second.twice, (1.5,)) is True
    assert is_cached(second.twice, (2,)) is False  # int64: another signature, not cached
    quiet = io.StringIO()
    assert announce_compile(second.twice, (1.5,), quiet) is False
    assert quiet.getvalue() == ""
    assert second.twice(1.5) == 3.0
    assert sum(second.twice.stats.cache_hits.values()) == 1  # loaded, as predicted


CFUNC_SRC = textwrap.dedent(
    """
    from numba.core import sigutils, types
    from numba.core.ccallback import CFunc

    def thrice(x):
        return 3.0 * x

    def build():
        cf = CFunc(thrice, sigutils.normalize_signature(types.float64(types.float64)), {}, {})
        cf.enable_caching()
        return cf
    """
)


def test_cfunc_cached_follows_numbas_disk_cache(tmp_path: Path) -> None:
    """The FFI handler's check (a numba cfunc): a miss before its first compile, a hit after."""
    path = tmp_path / "numba_cfunc_probe.py"
    path.write_text(CFUNC_SRC)
    cf = _fresh_module(path, "numba_cfunc_probe_a").build()
    assert cfunc_cached(cf) is False
    buf = io.StringIO()
    assert notice(cfunc_cached(cf), buf) is True and buf.getvalue() == COMPILE_NOTICE + "\n"
    cf.compile()
    assert cf._cache_hits == 0
    again = _fresh_module(path, "numba_cfunc_probe_b").build()
    assert cfunc_cached(again) is True
    quiet = io.StringIO()
    assert notice(cfunc_cached(again), quiet) is False and quiet.getvalue() == ""
    again.compile()
    assert again._cache_hits == 1  # loaded, as predicted
    assert cfunc_cached(object()) is None


def test_unknown_cache_layout_stays_quiet() -> None:
    """Something that is not a caching numba dispatcher: no guess, no notice."""
    assert is_cached(object(), (1.0,)) is None
    buf = io.StringIO()
    assert announce_compile(object(), (1.0,), buf) is False
    assert buf.getvalue() == ""


STEP = textwrap.dedent(
    """
    import numpy as np
    from opsrl.envs.core import BatchCore
    from opsrl.tasks.base import get_task

    core = BatchCore(get_task("leo"), 2, obs_model="ldr", ic="random")
    core.seed([0, 1])
    core.reset()
    core.step(np.zeros(2, dtype=np.int64))
    """
)


@pytest.mark.slow
def test_first_leo_run_says_it_compiles(tmp_path: Path) -> None:
    """A fresh NUMBA_CACHE_DIR: the notice once (~1 min of compiling), then never."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}

    def run() -> str:
        cmd = [sys.executable, "-c", STEP]
        return subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stderr

    assert COMPILE_NOTICE in run()
    assert COMPILE_NOTICE not in run()
