"""Headless Chromium for the tests that look at a page: found, or installed where it is missing and can be
(Debian's `chromium` package, as root with apt-get); under CI=true a missing browser fails the test."""
from __future__ import annotations

import html
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

# No network: no proxy reachable, no name resolves, and none of Chromium's own background connections.
OFFLINE = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--proxy-server=http://127.0.0.1:9", "--host-resolver-rules=MAP * ~NOTFOUND",
           "--force-device-scale-factor=1", "--hide-scrollbars"]


def chromium() -> str:
    """The browser's path; installs Debian's package where it is missing and can; else skip (fail under CI)."""
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if not found and os.geteuid() == 0 and shutil.which("apt-get"):
        env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
        subprocess.run(["apt-get", "install", "-y", "-q", "chromium"], env=env, capture_output=True, timeout=900)
        found = shutil.which("chromium")
    if not found:
        message = "headless Chromium not found (Debian: apt-get install chromium)"
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)
    return found


def run(browser: str, profile: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([browser, *OFFLINE, f"--user-data-dir={profile}", *args], capture_output=True, text=True,
                          timeout=120)


def image_boxes(browser: str, page: Path, width: int, tmp: Path) -> list[dict]:
    """Where the page's <img class="plot"> elements land at this window width, and whether each decoded:
    a copy of the page with a script that writes the boxes into the DOM once loaded, dumped."""
    probe = tmp / f"{page.stem}.layout.html"
    script = ("<script>addEventListener('load', () => document.body.setAttribute('data-boxes', JSON.stringify("
              "[...document.querySelectorAll('img.plot')].map(i => { const r = i.getBoundingClientRect(); "
              "return {id: i.id, left: r.left, top: r.top + scrollY, width: r.width, height: r.height, "
              "decoded: i.complete && i.naturalWidth > 0}; }))));</script>")
    probe.write_text(page.read_text().replace("</body>", script + "</body>"))
    out = run(browser, tmp / "profile-layout", f"--window-size={width},1000", "--dump-dom", probe.as_uri())
    attr = next((a for a in out.stdout.split('data-boxes="')[1:]), None)
    assert attr, f"no layout from Chromium: {out.stderr[-1500:]}"
    return json.loads(html.unescape(attr.split('"', 1)[0]))


def screenshot(browser: str, page: Path, width: int, height: int, tmp: Path) -> Path:
    shot = tmp / f"{page.stem}.png"
    out = run(browser, tmp / "profile-shot", f"--window-size={width},{height}", f"--screenshot={shot}",
              page.as_uri())
    assert shot.exists(), f"Chromium wrote no screenshot: {out.stderr[-1500:]}"
    return shot
