"""Open a report in headless Chromium and say what a reader would get: broken images, console
errors, network requests (a self-contained page makes none), where the parts of the first screen
sit, and a screenshot of it.

Chromium is driven through its DevTools protocol over a pipe (``--remote-debugging-pipe``: JSON
messages separated by NUL bytes on file descriptors 3 and 4), so nothing beyond the ``chromium``
binary is needed. The browser runs with a fresh profile and every background service off; the
viewport is set explicitly, so the layout does not depend on the machine. Used by the browser test
and by ``benchmarks/bench_report.py``.
"""

from __future__ import annotations

import base64
import json
import os
import select
import shutil
import signal
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["find_chromium", "PageCheck", "check_page"]

_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
          "--disable-background-networking", "--disable-component-update", "--disable-sync",
          "--disable-default-apps", "--disable-extensions", "--mute-audio", "--hide-scrollbars",
          "--remote-debugging-pipe")

#: what the page reports about itself once loaded
_PROBE = """(() => {
  const box = (sel) => { const e = document.querySelector(sel); if (!e) return null;
    const r = e.getBoundingClientRect();
    return {top: r.top + scrollY, bottom: r.bottom + scrollY, left: r.left + scrollX, right: r.right + scrollX,
            width: r.width, overflow: e.scrollWidth > e.clientWidth + 1}; };
  const imgs = Array.from(document.images);
  return {
    images: imgs.length,
    broken: imgs.filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.alt || i.src.slice(0, 60)),
    missing_alt: imgs.filter(i => !i.alt).length,
    boxes: Object.fromEntries(SELECTORS.map(s => [s, box(s)])),
    height: document.documentElement.scrollHeight,
  };
})()"""


def find_chromium() -> str | None:
    """the Chromium binary on PATH (Debian's ``chromium``), or None"""
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


@dataclass
class PageCheck:
    """What opening the page showed."""

    images: int = 0
    broken_images: list = field(default_factory=list)
    missing_alt: int = 0
    console_errors: list = field(default_factory=list)
    requests: list = field(default_factory=list)
    """URLs the page asked for beyond itself and its data: URIs (a self-contained page has none)"""
    boxes: dict = field(default_factory=dict)
    """CSS selector -> {top, bottom, left, right, width} in page pixels and ``overflow`` (its content is wider than
    it: scrolls sideways); None: not on the page"""
    height: int = 0
    screenshot: bytes = b""
    """PNG of the first screen (the viewport)"""


#: Chromium puts unix sockets (its process singleton) in its profile and temporary folders; a socket
#: path is limited to 107 bytes, so a long TMPDIR (as on macOS, or a CI's) makes it fail to start
_MAX_TEMP_DIR = 60


def _short_temp_dir() -> str | None:
    """a temporary folder short enough for Chromium's sockets: TMPDIR when it is, else /tmp, /var/tmp or
    /dev/shm (the first writable one); None (the default) when none is"""
    default = tempfile.gettempdir()
    if len(default) <= _MAX_TEMP_DIR:
        return None
    for d in ("/tmp", "/var/tmp", "/dev/shm"):
        if os.path.isdir(d) and os.access(d, os.W_OK | os.X_OK):
            return d
    return None


class _Pipe:
    def __init__(self, binary: str, profile: str):
        to_child_r, self._w = os.pipe()
        self._r, from_child_w = os.pipe()
        actions = [(os.POSIX_SPAWN_DUP2, to_child_r, 3), (os.POSIX_SPAWN_DUP2, from_child_w, 4),
                   (os.POSIX_SPAWN_OPEN, 0, os.devnull, os.O_RDONLY, 0),
                   (os.POSIX_SPAWN_OPEN, 1, os.devnull, os.O_WRONLY, 0),
                   (os.POSIX_SPAWN_OPEN, 2, os.devnull, os.O_WRONLY, 0)]
        self.pid = os.posix_spawn(binary, [binary, *_FLAGS, f"--user-data-dir={profile}", "about:blank"],
                                  dict(os.environ, TMPDIR=str(Path(profile).parent)), file_actions=actions)
        os.close(to_child_r)
        os.close(from_child_w)
        self._buf = b""
        self._id = 0
        self.events = []

    def send(self, method: str, params: dict | None = None, session: str | None = None, timeout: float = 60.0):
        """send a command and wait for its answer (events that arrive meanwhile are kept)"""
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        while True:
            m = self._next(timeout)
            if m.get("id") == self._id:
                if "error" in m:
                    raise RuntimeError(f"Chromium {method}: {m['error'].get('message')}")
                return m.get("result", {})
            self.events.append(m)

    def wait_event(self, method: str, timeout: float = 60.0) -> dict:
        for i, m in enumerate(self.events):
            if m.get("method") == method:
                return self.events.pop(i)
        while True:
            m = self._next(timeout)
            if m.get("method") == method:
                return m
            self.events.append(m)

    def _next(self, timeout: float) -> dict:
        deadline = time.monotonic() + timeout
        while b"\0" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._r], [], [], left)[0]:
                raise TimeoutError(f"Chromium did not answer within {timeout:g} s")
            chunk = os.read(self._r, 1 << 20)
            if not chunk:
                raise RuntimeError("Chromium closed the DevTools pipe (did it start?)")
            self._buf += chunk
        raw, self._buf = self._buf.split(b"\0", 1)
        return json.loads(raw)

    def close(self):
        try:
            os.write(self._w, json.dumps({"id": 0, "method": "Browser.close"}).encode() + b"\0")
        except OSError:
            pass
        for _ in range(50):
            done, _status = os.waitpid(self.pid, os.WNOHANG)
            if done:
                break
            time.sleep(0.1)
        else:
            os.kill(self.pid, signal.SIGKILL)
            os.waitpid(self.pid, 0)
        os.close(self._w)
        os.close(self._r)


def check_page(path, *, width: int = 1280, height: int = 1200, selectors=("#summary",), binary: str | None = None,
               timeout: float = 120.0) -> PageCheck:
    """open ``path`` (an HTML file) in headless Chromium with a ``width`` x ``height`` viewport,
    wait for its load event and return a :class:`PageCheck`"""
    binary = binary or find_chromium()
    if binary is None:
        raise FileNotFoundError("no Chromium binary on PATH (Debian: apt-get install chromium)")
    url = Path(path).resolve().as_uri()
    with tempfile.TemporaryDirectory(prefix="piezostage-chromium-", dir=_short_temp_dir()) as profile:
        cdp = _Pipe(binary, profile)
        try:
            target = cdp.send("Target.createTarget", {"url": "about:blank"}, timeout=timeout)["targetId"]
            s = cdp.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
            for domain in ("Page", "Runtime", "Log", "Network"):
                cdp.send(f"{domain}.enable", session=s)
            cdp.send("Emulation.setDeviceMetricsOverride", {"width": width, "height": height, "deviceScaleFactor": 1,
                                                            "mobile": False}, session=s)
            cdp.send("Page.navigate", {"url": url}, session=s, timeout=timeout)
            _wait_session_event(cdp, s, "Page.loadEventFired", timeout)
            probe = _PROBE.replace("SELECTORS", json.dumps(list(selectors)))
            res = cdp.send("Runtime.evaluate", {"expression": probe, "returnByValue": True}, session=s)
            info = res["result"]["value"]
            shot = cdp.send("Page.captureScreenshot", {"format": "png", "clip": {
                "x": 0, "y": 0, "width": width, "height": height, "scale": 1}}, session=s, timeout=timeout)
        finally:
            cdp.close()
    out = PageCheck(images=info["images"], broken_images=info["broken"], missing_alt=info["missing_alt"],
                    boxes=info["boxes"], height=info["height"], screenshot=base64.b64decode(shot["data"]))
    for m in cdp.events:
        p, method = m.get("params", {}), m.get("method")
        if method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            out.console_errors.append(" ".join(str(a.get("value", a.get("description", ""))) for a in p.get("args", [])))
        elif method == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            out.console_errors.append((d.get("exception") or {}).get("description") or d.get("text", "exception"))
        elif method == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            out.console_errors.append(p["entry"].get("text", ""))
        elif method == "Network.requestWillBeSent":
            u = p.get("request", {}).get("url", "")
            if not u.startswith("data:") and u != url:
                out.requests.append(u)
    return out


def _wait_session_event(cdp: _Pipe, session: str, method: str, timeout: float) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        m = cdp.wait_event(method, timeout=max(0.1, deadline - time.monotonic()))
        if m.get("sessionId") == session:
            return m
