"""Headless Chromium driven over the DevTools protocol on a pipe (--remote-debugging-pipe): no websocket, no package.

Used to check the dashboard in a real browser and to take its screenshot for the docs.
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import select
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from treegen.errors import TreegenError

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome", "headless_shell")
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-extensions", "--disable-default-apps", "--mute-audio", "--hide-scrollbars",
         "--remote-debugging-pipe")


_SHIM = ("import os, sys; r, w = int(sys.argv[1]), int(sys.argv[2]); os.dup2(r, 3); os.dup2(w, 4); "
         "os.close(r); os.close(w); os.execv(sys.argv[3], sys.argv[3:])")


def find_chromium() -> str | None:
    """The browser to drive: $TREEGEN_CHROMIUM if set, else the first Chromium-family browser on PATH."""
    named = os.environ.get("TREEGEN_CHROMIUM")
    if named:
        return shutil.which(named) or (named if os.access(named, os.X_OK) else None)
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


class Browser:
    """One headless browser with one page; every console message, exception and log entry is kept in .console."""

    def __init__(self, executable: str | None = None, width: int = 1400, height: int = 1000, timeout: float = 60.0):
        self.executable = executable or find_chromium()
        if self.executable is None:
            raise TreegenError("no Chromium found (install Debian's chromium, or set TREEGEN_CHROMIUM)")
        self.width, self.height, self.timeout = width, height, timeout
        self.console: list[dict] = []
        self._events: list[dict] = []
        self._next_id = 0
        self._buffer = b""

    # --- lifetime ---------------------------------------------------------------------------------
    def __enter__(self) -> "Browser":
        self._profile = tempfile.mkdtemp(prefix="treegen-chromium-")
        self._stderr = tempfile.TemporaryFile()
        to_browser_r, self._to_browser = os.pipe()
        self._from_browser, from_browser_w = os.pipe()
        to_browser_r, from_browser_w = _above_4(to_browser_r), _above_4(from_browser_w)
        # the protocol pipe is the browser's fd 3 (it reads) and fd 4 (it writes); a small exec shim puts it there
        argv = [sys.executable, "-c", _SHIM, str(to_browser_r), str(from_browser_w), self.executable, *FLAGS,
                f"--user-data-dir={self._profile}", f"--window-size={self.width},{self.height}", "about:blank"]
        try:
            self._proc = subprocess.Popen(argv, pass_fds=(to_browser_r, from_browser_w), stdin=subprocess.DEVNULL,
                                          stdout=subprocess.DEVNULL, stderr=self._stderr)
        finally:
            os.close(to_browser_r)
            os.close(from_browser_w)
        try:
            target = self.send("Target.createTarget", {"url": "about:blank"}, session=False)["targetId"]
            self._session = self.send("Target.attachToTarget", {"targetId": target, "flatten": True},
                                      session=False)["sessionId"]
            for domain in ("Page", "Runtime", "Log"):
                self.send(f"{domain}.enable")
            self.send("Emulation.setDeviceMetricsOverride",
                      {"width": self.width, "height": self.height, "deviceScaleFactor": 1, "mobile": False})
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc) -> None:
        try:
            if self._proc.poll() is None:
                try:
                    self.send("Browser.close", session=False, timeout=5.0)
                except (TreegenError, OSError):
                    pass
                try:
                    self._proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    self._proc.kill()
                    self._proc.wait()
        finally:
            for fd in (self._to_browser, self._from_browser):
                try:
                    os.close(fd)
                except OSError:
                    pass
            self._stderr.close()
            shutil.rmtree(self._profile, ignore_errors=True)

    # --- the protocol ------------------------------------------------------------------------------
    def send(self, method: str, params: dict | None = None, session: bool = True, timeout: float | None = None):
        """Send one command and wait for its answer; events that arrive meanwhile are recorded."""
        self._next_id += 1
        msg = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = self._session
        os.write(self._to_browser, json.dumps(msg).encode() + b"\0")
        while True:
            reply = self._read(timeout)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise TreegenError(f"chromium: {method} failed: {reply['error'].get('message')}")
                return reply.get("result", {})
            self._record(reply)

    def wait_event(self, method: str, timeout: float | None = None) -> dict:
        """The next event of this kind (one that already arrived counts)."""
        for k, ev in enumerate(self._events):
            if ev.get("method") == method:
                return self._events.pop(k)
        while True:
            ev = self._read(timeout)
            self._record(ev)
            if ev.get("method") == method:
                self._events.remove(ev)
                return ev

    def _read(self, timeout: float | None) -> dict:
        deadline = time.monotonic() + (timeout or self.timeout)
        while b"\0" not in self._buffer:
            left = deadline - time.monotonic()
            ready, _, _ = select.select([self._from_browser], [], [], max(left, 0.0))
            if not ready:
                raise TreegenError(f"chromium: no answer within {timeout or self.timeout:g} s{self._stderr_tail()}")
            chunk = os.read(self._from_browser, 1 << 20)
            if not chunk:
                raise TreegenError(f"chromium: the browser closed its protocol pipe{self._stderr_tail()}")
            self._buffer += chunk
        raw, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(raw)

    def _stderr_tail(self) -> str:
        self._stderr.seek(0)
        tail = self._stderr.read().decode(errors="replace").strip().splitlines()[-3:]
        return (": " + " | ".join(tail)) if tail else ""

    def _record(self, ev: dict) -> None:
        method, p = ev.get("method"), ev.get("params", {})
        if method == "Runtime.consoleAPICalled":
            text = " ".join(str(a.get("value", a.get("description", ""))) for a in p.get("args", []))
            self.console.append({"kind": "console", "level": p.get("type"), "text": text})
        elif method == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            self.console.append({"kind": "exception", "level": "error",
                                 "text": d.get("exception", {}).get("description") or d.get("text", "")})
        elif method == "Log.entryAdded":
            e = p.get("entry", {})
            self.console.append({"kind": f"log:{e.get('source')}", "level": e.get("level"), "text": e.get("text", "")})
        elif method:
            self._events.append(ev)
            del self._events[:-200]  # keep the recent ones only; nothing waits on old events

    # --- what a test or a script does -----------------------------------------------------------------
    def open(self, url: str) -> None:
        """Navigate and wait until the page has loaded and painted twice."""
        self._events = [ev for ev in self._events if ev.get("method") != "Page.loadEventFired"]
        reply = self.send("Page.navigate", {"url": url})
        if reply.get("errorText"):
            raise TreegenError(f"chromium: cannot open {url}: {reply['errorText']}")
        if "loaderId" in reply:  # a same-document navigation (a new #fragment) has none and fires no load event
            self.wait_event("Page.loadEventFired")
        self.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")

    def evaluate(self, expression: str):
        """The JSON value of a JavaScript expression in the page (a promise is awaited)."""
        reply = self.send("Runtime.evaluate", {"expression": expression, "returnByValue": True, "awaitPromise": True})
        if "exceptionDetails" in reply:
            d = reply["exceptionDetails"]
            raise TreegenError(f"chromium: {expression!r} threw {d.get('exception', {}).get('description') or d}")
        return reply.get("result", {}).get("value")

    def press(self, key: str, code: str, key_code: int, shift: bool = False) -> None:
        """A real key press (down, then up) as the keyboard would send it to the focused element."""
        modifiers = 8 if shift else 0
        common = {"key": key, "code": code, "windowsVirtualKeyCode": key_code, "modifiers": modifiers}
        down = dict(common, type="keyDown", **({"text": key} if len(key) == 1 else {}))
        self.send("Input.dispatchKeyEvent", down)
        self.send("Input.dispatchKeyEvent", dict(common, type="keyUp"))

    def screenshot(self, path: Path | str) -> Path:
        data = self.send("Page.captureScreenshot", {"format": "png"})["data"]
        path = Path(path)
        path.write_bytes(base64.b64decode(data))
        return path


def _above_4(fd: int) -> int:
    """The same pipe end on a number above 4, so moving it onto fd 3 or 4 in the shim cannot clobber the other."""
    high = fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 10)
    os.close(fd)
    return high


def file_url(path: Path | str, fragment: str = "") -> str:
    url = Path(path).resolve().as_uri()
    return f"{url}#{fragment}" if fragment else url
