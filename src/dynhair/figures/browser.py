"""A headless Chromium to look at a viewer page (:mod:`dynhair.figures.viewer`) as a reader
would: a screenshot, and what the page says about itself after its first frame.

Debian's ``chromium`` (``apt-get install chromium``) with its software WebGL (SwiftShader)
works on a machine without a GPU. :func:`find_chromium` returns None where there is none;
the report then says so instead of showing the screenshot.

The page's state is read from its DOM (``--dump-dom``): the viewer writes ``data-ready`` and
``data-frame`` on ``<body>`` after its first drawn frame and every console error or uncaught
exception into ``<pre id="viewer-errors">``. Chromium's own console messages (stderr with
``--enable-logging``) are scanned for errors as well.
"""

from __future__ import annotations

import html
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

__all__ = ["PageState", "find_chromium", "page_state", "screenshot"]

_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
_FLAGS = ("--headless", "--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader",
          "--disable-gpu-sandbox", "--disable-background-networking", "--disable-component-update",
          "--disable-sync", "--no-first-run", "--hide-scrollbars", "--mute-audio")


def find_chromium() -> str | None:
    """Path of a Chromium (or Chrome) executable: ``$DYNHAIR_CHROMIUM`` or the first of
    chromium, chromium-browser, google-chrome on ``PATH``; None if there is none."""
    env = os.environ.get("DYNHAIR_CHROMIUM")
    if env:
        return env if shutil.which(env) or Path(env).is_file() else None
    for name in _NAMES:
        if path := shutil.which(name):
            return path
    return None


def _run(page, extra: list[str], fragment: str, size, budget_ms: int, timeout_s: float,
         chromium: str | None):
    exe = chromium or find_chromium()
    if exe is None:
        raise FileNotFoundError("no chromium on PATH: apt-get install chromium (or set "
                                "DYNHAIR_CHROMIUM to a Chrome/Chromium executable)")
    url = Path(page).resolve().as_uri() + (f"#{fragment}" if fragment else "")
    with tempfile.TemporaryDirectory(prefix="dynhair-chromium-") as profile:
        cmd = [exe, *_FLAGS, f"--user-data-dir={profile}", f"--window-size={size[0]},{size[1]}",
               f"--virtual-time-budget={int(budget_ms)}", "--enable-logging=stderr", "--v=0",
               *extra, url]
        try:
            return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s,
                                  cwd=profile)
        except subprocess.TimeoutExpired:
            raise TimeoutError(f"chromium took more than {timeout_s:.0f} s on {url}") from None


def _console_errors(stderr: str) -> list[str]:
    """Chromium's console messages of level error ("Uncaught …", failed loads) in its log."""
    out = []
    for line in stderr.splitlines():
        if ":CONSOLE" in line and ("Uncaught" in line or "ERROR" in line.split("CONSOLE")[0]
                                   or "Failed to load" in line):
            out.append(line.strip())
    return out


def screenshot(page, png, fragment: str = "", size=(1000, 800), budget_ms: int = 8000,
               timeout_s: float = 120.0, chromium: str | None = None) -> Path:
    """Screenshot ``page`` (an HTML file) opened with ``#fragment`` into ``png``.

    size : window (width, height) px; budget_ms : virtual time the page gets before the
    picture (it waits for the first frame drawn). Raises FileNotFoundError without chromium,
    RuntimeError when chromium writes no picture."""
    png = Path(png).resolve()
    png.unlink(missing_ok=True)
    r = _run(page, [f"--screenshot={png}"], fragment, size, budget_ms, timeout_s, chromium)
    if not png.is_file():
        raise RuntimeError(f"chromium wrote no screenshot of {page} (exit {r.returncode}): "
                           f"{r.stderr.strip()[-800:]}")
    return png


@dataclass(frozen=True)
class PageState:
    """What the viewer page reported after its first frame: ``ready`` (it drew one),
    ``frame`` (shown), ``errors`` (console errors, uncaught exceptions), ``title``."""

    ready: bool
    frame: int | None
    errors: list
    title: str


def page_state(page, fragment: str = "", size=(1000, 800), budget_ms: int = 8000,
               timeout_s: float = 120.0, chromium: str | None = None) -> PageState:
    """Open ``page`` headless with ``#fragment`` and read its DOM (``--dump-dom``)."""
    r = _run(page, ["--dump-dom"], fragment, size, budget_ms, timeout_s, chromium)
    dom = r.stdout
    body = re.search(r"<body([^>]*)>", dom)
    attrs = body.group(1) if body else ""
    frame = re.search(r'data-frame="(\d+)"', attrs)
    pre = re.search(r'<pre id="viewer-errors">(.*?)</pre>', dom, re.S)
    errors = [html.unescape(e) for e in (pre.group(1).splitlines() if pre else []) if e.strip()]
    errors += _console_errors(r.stderr)
    if not dom.strip():
        errors.append(f"chromium printed no DOM (exit {r.returncode}): {r.stderr.strip()[-500:]}")
    title = re.search(r"<title>(.*?)</title>", dom, re.S)
    return PageState('data-ready="1"' in attrs, int(frame.group(1)) if frame else None, errors,
                     html.unescape(title.group(1)) if title else "")
