"""Tasks: one sub-package per reference problem; the registry is in :mod:`opsrl.tasks.base`.

:data:`BUILTIN_TASKS` is the one list of the built-in tasks (imported lazily, by
:func:`opsrl.tasks.base.get_task`); third-party tasks use the ``opsrl.tasks`` entry-point
group or :func:`opsrl.tasks.base.register_task`.
"""

BUILTIN_TASKS: dict[str, str] = {
    "stationkeep": "opsrl.tasks.stationkeep.task:make_task",
    "leo": "opsrl.tasks.leo.task:make_task",
}
"""Built-in task name -> ``"module:factory"`` of its :class:`~opsrl.tasks.base.Task`."""

DEFAULT_TASK = "stationkeep"
"""The task a command uses when none is named (the paper's main example)."""
