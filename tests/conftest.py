"""Test-wide settings: one torch thread (two were measured 2-3x slower here for 64x64 nets).

The CLI's CPU-ISA settings (``opsrl.cli._xla_cpu_isa_default``, ``_mkl_cbwr_default``) are
applied before jax or torch loads, so in-process training computes as the ``opsrl`` processes
a test starts do (a resume in-process of a run a subprocess began must equal a straight run).
"""

from __future__ import annotations

from opsrl import cli

cli._xla_cpu_isa_default()
cli._mkl_cbwr_default()

import torch  # noqa: E402  (after MKL_CBWR is set)

torch.set_num_threads(1)
