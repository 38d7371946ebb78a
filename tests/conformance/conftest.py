"""Registers the tiny test task, so that every registry-driven check also runs on it."""

from __future__ import annotations

from opsrl.envs.registration import register_all
from opsrl.tasks.base import register_task
from tests.conformance.tiny_task import make_task

register_task("battery", make_task)
register_all()  # its Gymnasium id, opsrl-test/Battery-v0
