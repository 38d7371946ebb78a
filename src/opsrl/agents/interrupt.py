"""Ctrl-C and SIGTERM during training: the exception a stopped run raises, and the handler.

Shared by both trainers (:mod:`.ppo`, :mod:`.jax_ppo`): the first SIGINT or SIGTERM raises
:class:`Interrupted`; signals arriving while a checkpoint is written are held back until it is
on disk (:meth:`Signals.deferred`), so an interruption never loses or half-writes one.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from types import FrameType
from typing import Any


class Interrupted(KeyboardInterrupt):
    """Training stopped by SIGINT (Ctrl-C) or SIGTERM.

    Attributes:
        signum: the signal.
        checkpoint_timesteps: timesteps of the checkpoint now on disk, None if there is none.
        run_dir: the run directory, None if it was not created yet.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.checkpoint_timesteps: int | None = None
        self.run_dir: Path | None = None

    @property
    def exit_code(self) -> int:
        """128 + signal number: 130 for SIGINT, 143 for SIGTERM."""
        return 128 + self.signum


class Signals:
    """SIGINT and SIGTERM handling for a training session.

    The first signal raises :class:`Interrupted`; later signals, and any arriving inside
    :meth:`deferred` (while a checkpoint is written), are noted and do not interrupt.
    """

    def __init__(self, note: Callable[[str], None] | None = None) -> None:
        self.fired: int | None = None
        self._defer = 0
        self._pending: int | None = None
        self._old: dict[int, Any] = {}
        self._note = note

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        if self.fired is not None or self._defer:
            self._pending = self._pending or signum
            if self._note is not None:
                self._note("saving the checkpoint; it takes a moment")
            return
        self.fired = signum
        raise Interrupted(signum)

    def __enter__(self) -> Signals:
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        """Hold signals back inside the block (a checkpoint write); the first then raises."""
        self._defer += 1
        try:
            yield
        finally:
            self._defer -= 1
        if not self._defer and self._pending is not None and self.fired is None:
            self.fired, self._pending = self._pending, None
            raise Interrupted(self.fired)
