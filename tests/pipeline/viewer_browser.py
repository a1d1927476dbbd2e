"""A real headless Chromium driven over the DevTools protocol, for the web viewer's tests.

Chromium's ``--screenshot`` flag takes its picture at the page's load (or after a *virtual* time
budget that fast-forwards timers), which says nothing about what a page shows once it has fetched
and drawn, nor after it changed. So the tests talk to the browser: ``--remote-debugging-pipe`` gives
the protocol on file descriptors 3 (commands in) and 4 (replies out), NUL-separated JSON, with only
the standard library.
"""

from __future__ import annotations

import base64
import io
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np
import pytest
from PIL import Image


class Browser:
    """A headless Chromium with one page.

    Args:
        size: the window's (width, height) in CSS pixels.
    """

    def __init__(self, size=(640, 480)) -> None:
        executable = shutil.which("chromium")
        if executable is None:  # the set-up installs it: its absence is a broken set-up, not a reason to skip
            pytest.fail("chromium is not installed: run scripts/bootstrap.sh (make setup)")
        self._profile = tempfile.mkdtemp(prefix="text2mesh-chromium-")
        commands_read, self._commands = os.pipe()
        self._replies, replies_write = os.pipe()
        # the protocol's descriptors must be 3 (commands in) and 4 (replies out) in the browser: a small
        # trampoline moves the two it is passed there, wherever they happen to be in this process
        move = (f"import os, sys; os.dup2({commands_read}, 3); os.dup2({replies_write}, 4); "
                f"os.execv(sys.argv[1], sys.argv[1:])")
        self._process = subprocess.Popen(
            [sys.executable, "-c", move, executable, "--headless", "--no-sandbox", "--disable-gpu",
             "--remote-debugging-pipe", f"--user-data-dir={self._profile}", f"--window-size={size[0]},{size[1]}",
             "--hide-scrollbars", "about:blank"],
            pass_fds=(commands_read, replies_write), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(commands_read)
        os.close(replies_write)
        self._next_id, self._buffer = 0, b""
        target = self._call("Target.createTarget", {"url": "about:blank"})["targetId"]
        self._session = self._call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]

    def _call(self, method: str, params: dict | None = None, session: bool = False, timeout: float = 60) -> dict:
        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = self._session
        os.write(self._commands, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while True:
            while b"\0" in self._buffer:
                raw, self._buffer = self._buffer.split(b"\0", 1)
                reply = json.loads(raw)
                if reply.get("id") == self._next_id:  # events (no id) are not asked for here
                    if "error" in reply:
                        raise RuntimeError(f"{method}: {reply['error']}")
                    return reply["result"]
            if time.monotonic() > deadline or self._process.poll() is not None:
                raise RuntimeError(f"chromium gave no reply to {method} within {timeout} s")
            chunk = os.read(self._replies, 1 << 20)
            if not chunk:
                raise RuntimeError("chromium closed the protocol pipe")
            self._buffer += chunk

    def open(self, url: str, timeout: float = 30) -> None:
        """Load ``url`` and wait until the page has loaded (its scripts then fetch and draw on their own)."""
        self._call("Page.navigate", {"url": url}, session=True)
        self.wait_for(lambda: self.evaluate("document.readyState === 'complete' && location.href !== 'about:blank'"),
                      timeout, f"{url} loaded")

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page (awaited when it is a promise)."""
        result = self._call("Runtime.evaluate", {"expression": expression, "returnByValue": True,
                                                 "awaitPromise": True}, session=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def screenshot(self, selector: str) -> np.ndarray | None:
        """[H, W, 3] float32 in [0, 1]: what the first element matching ``selector`` shows on the screen
        now; None while the page has no such element."""
        box = self.evaluate(f"(() => {{ const e = document.querySelector({json.dumps(selector)}); if (!e) return null; "
                            f"const r = e.getBoundingClientRect(); return [r.x, r.y, r.width, r.height]; }})()")
        if box is None or box[2] < 1 or box[3] < 1:
            return None
        clip = dict(zip(("x", "y", "width", "height"), box), scale=1)
        data = self._call("Page.captureScreenshot", {"format": "png", "clip": clip}, session=True)["data"]
        with Image.open(io.BytesIO(base64.b64decode(data))) as image:
            return np.asarray(image.convert("RGB")).astype(np.float32) / 255

    def press(self, key: str) -> None:
        for kind in ("keyDown", "keyUp"):
            self._call("Input.dispatchKeyEvent", {"type": kind, "key": key, "text": key}, session=True)

    def drag(self, start, end, steps: int = 8) -> None:
        """Press the left button at ``start`` (x, y), move to ``end`` in ``steps``, release."""
        self._call("Input.dispatchMouseEvent", {"type": "mousePressed", "x": start[0], "y": start[1],
                                                "button": "left", "buttons": 1, "clickCount": 1}, session=True)
        for step in range(1, steps + 1):
            x = start[0] + (end[0] - start[0]) * step / steps
            y = start[1] + (end[1] - start[1]) * step / steps
            self._call("Input.dispatchMouseEvent", {"type": "mouseMoved", "x": x, "y": y, "button": "left",
                                                    "buttons": 1}, session=True)
        self._call("Input.dispatchMouseEvent", {"type": "mouseReleased", "x": end[0], "y": end[1],
                                                "button": "left", "buttons": 0, "clickCount": 1}, session=True)

    def wait_for(self, check, timeout: float, what: str):
        """Call ``check()`` until it returns something other than None or False (returned), or fail
        after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while True:
            value = check()
            if value is not None and value is not False:
                return value
            if time.monotonic() > deadline:
                pytest.fail(f"the page did not show {what} within {timeout} s")
            time.sleep(0.25)

    def close(self) -> None:
        try:
            self._call("Browser.close", timeout=10)
        except (RuntimeError, OSError):
            pass
        try:
            self._process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait(timeout=10)
        for fd in (self._commands, self._replies):
            os.close(fd)
        shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
