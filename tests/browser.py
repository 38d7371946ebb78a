"""Headless Chromium for the browser tests (the report's and the docs site's).

:func:`chromium` runs one headless command (``--dump-dom``, ``--screenshot``);
:func:`evaluate_until` loads a page and polls a JavaScript expression over the DevTools
protocol (on a pipe: no port, no extra package) until it returns a truthy value, for pages
whose content comes later than the load event (the docs' search runs in a web worker, which
``--virtual-time-budget`` does not wait for).
"""

from __future__ import annotations

import base64
import json
import os
import select
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars")


def chromium(*args: str) -> str:
    """Run headless Chromium with ``args``; its stdout (e.g. the DOM of ``--dump-dom``)."""
    assert CHROMIUM is not None
    cmd = [CHROMIUM, *FLAGS, *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=90, check=True).stdout


class _Pipe:
    """The DevTools protocol over ``--remote-debugging-pipe`` (fd 3 in, fd 4 out, NUL-framed)."""

    def __init__(self) -> None:
        assert CHROMIUM is not None
        to_r, to_w = os.pipe()
        from_r, from_w = os.pipe()

        def fds() -> None:  # in the child, before exec: the protocol's two descriptors
            os.dup2(to_r, 3)
            os.dup2(from_w, 4)
            os.set_inheritable(3, True)
            os.set_inheritable(4, True)

        self.proc = subprocess.Popen(
            [CHROMIUM, *FLAGS, "--remote-debugging-pipe"],
            close_fds=False,
            preexec_fn=fds,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        os.close(to_r)
        os.close(from_w)
        self.out = os.fdopen(to_w, "wb", buffering=0)
        self.inp = os.fdopen(from_r, "rb", buffering=0)
        self.buf = b""
        self.n = 0

    def send(self, method: str, params: dict[str, Any], session: str | None = None) -> Any:
        self.n += 1
        msg: dict[str, Any] = {"id": self.n, "method": method, "params": params}
        if session is not None:
            msg["sessionId"] = session
        self.out.write(json.dumps(msg).encode() + b"\0")
        while True:
            while b"\0" not in self.buf:
                if not select.select([self.inp], [], [], 30)[0]:
                    raise TimeoutError(f"chromium did not answer {method}")
                chunk = self.inp.read(1 << 16)
                if not chunk:
                    raise EOFError(f"chromium exited during {method}")
                self.buf += chunk
            raw, self.buf = self.buf.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") == self.n:
                return reply.get("result", {})

    def close(self) -> None:
        try:
            self.send("Browser.close", {})
        except (OSError, EOFError, TimeoutError):
            pass
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)


def evaluate_until(
    url: str, expression: str, timeout_s: float = 45.0, screenshot: Path | None = None
) -> Any:
    """Load ``url``; the first truthy value of ``expression`` (polled), or None at the timeout.

    With ``screenshot``, the 1400 x 900 viewport is saved there as PNG once the value came.
    """
    pipe = _Pipe()
    try:
        target = pipe.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = pipe.send("Target.attachToTarget", {"targetId": target, "flatten": True})[
            "sessionId"
        ]
        size = {"width": 1400, "height": 900, "deviceScaleFactor": 1, "mobile": False}
        pipe.send("Emulation.setDeviceMetricsOverride", size, session)
        pipe.send("Page.navigate", {"url": url}, session)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            res = pipe.send(
                "Runtime.evaluate", {"expression": expression, "returnByValue": True}, session
            )
            value = res.get("result", {}).get("value")
            if value:
                if screenshot is not None:
                    png = pipe.send("Page.captureScreenshot", {"format": "png"}, session)["data"]
                    screenshot.write_bytes(base64.b64decode(png))
                return value
            time.sleep(0.5)
        return None
    finally:
        pipe.close()
