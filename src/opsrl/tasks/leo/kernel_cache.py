"""Whether numba's disk cache holds a compiled function, and the notice of a first compile.

The LEO surrogate kernel (:mod:`opsrl.tasks.leo.surrogate_kernel`) takes about a minute to
compile; numba caches the machine code on disk (``cache=True``: ``__pycache__`` beside the
source, or ``NUMBA_CACHE_DIR``), so only the first run of a fresh install pays it. That run
says so on stderr before it starts (``make demo`` otherwise showed nothing for ~60 s before
its first progress bar); a run that loads the kernel from the cache prints nothing.

This imports numba only through the dispatcher it is given.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any, TextIO

COMPILE_NOTICE = "compiling the LEO surrogate kernel (first run only, ~1 min) ..."


def is_cached(dispatcher: Any, args: Sequence[Any]) -> bool | None:
    """Whether numba's disk cache holds ``dispatcher``'s code for a call with ``args``.

    The key is the one numba's ``Dispatcher.compile`` looks up (the argument types of
    ``args``, this machine's code generator, the function's bytecode) in the function's
    cache index, so the answer is what the call will find. Nothing is loaded or compiled.

    Returns:
        True or False; None when numba's cache cannot be read this way (caching off, or a
        numba whose internals differ), so the caller can stay quiet rather than guess.
    """
    try:
        cache = dispatcher._cache
        file = cache._cache_file
        sig = tuple(dispatcher.typeof_pyval(a) for a in args)
        key = cache._index_key(sig, dispatcher.targetctx.codegen())
        return key in file._load_index()
    except (AttributeError, TypeError, ValueError, OSError):
        return None


def cfunc_cached(cfunc: Any) -> bool | None:
    """Whether numba's disk cache holds the code of a ``numba.core.ccallback.CFunc``.

    The CFunc must be built with caching enabled but not compiled yet (what ``numba.cfunc(...,
    cache=True)`` does in one step); the key is the one its ``compile`` looks up (its signature
    and this machine's code generator). None when numba's cache cannot be read this way.
    """
    try:
        cache = cfunc._cache
        key = cache._index_key(cfunc._sig, cfunc._targetdescr.target_context.codegen())
        return key in cache._cache_file._load_index()
    except (AttributeError, TypeError, ValueError, OSError):
        return None


def notice(cached: bool | None, stream: TextIO | None = None) -> bool:
    """Print :data:`COMPILE_NOTICE` when ``cached`` is False (a compile follows); whether it did."""
    if cached is not False:
        return False
    print(COMPILE_NOTICE, file=sys.stderr if stream is None else stream, flush=True)
    return True


def announce_compile(dispatcher: Any, args: Sequence[Any], stream: TextIO | None = None) -> bool:
    """Print :data:`COMPILE_NOTICE` to ``stream`` (stderr) when the call with ``args`` compiles.

    It compiles when this process has no code for the dispatcher yet and the disk cache holds
    none for these argument types. Returns whether the notice was printed.
    """
    if getattr(dispatcher, "signatures", None):  # compiled or loaded in this process already
        return False
    return notice(is_cached(dispatcher, args), stream)
