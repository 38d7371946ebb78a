"""Operations procedures: plan, export, re-verify (paper Fig. 5); the onboard policy (Fig. 4).

Plan ahead with the ground simulator, export the timeline, re-verify it, and export the
policy for onboard use.

* :mod:`.limits`: Table 1's operational and safety limits, read from a task's safety
  abstraction (never named per task here).
* :mod:`.start`: start states (an IC preset or a user's ``opsrl-start/1`` file).
* :mod:`.procedure`: the ``opsrl-procedure/1`` document (JSON Schema, CSV, summary).
* :mod:`.plan`: ``opsrl plan``, the closed-loop propagation that emits a procedure.
* :mod:`.verify`: ``opsrl verify-procedure``, the open-loop replay (with dispersions).
* :mod:`.export` and :mod:`.onboard`: ``opsrl export`` and the numpy-only onboard policy.
"""
