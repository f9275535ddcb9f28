"""A headless Chromium for the panel's tests and screenshots: Debian's chromium through chromium-driver.

Selenium is told where both are, so it never looks for (or downloads) a
browser or a driver of its own. Each browser gets a temporary directory of
its own, removed when it is quit: a Chromium that chromedriver ends at quit
leaves its singleton socket's directory behind, and on a CI host or a
station PC those piled up in /tmp.
"""

from __future__ import annotations

import os
import shutil
import tempfile

from compass_eol.common.errors import BadInputError

CHROMIUM = ("chromium", "chromium-browser", "google-chrome")
DRIVER = ("chromedriver", "chromium-driver")


class BrowserMissing(BadInputError, RuntimeError):
    """No Chromium or no chromedriver on this machine (Debian: apt install chromium chromium-driver)."""


def find(names: tuple[str, ...]) -> str | None:
    for n in names:
        p = shutil.which(n)
        if p:
            return p
    return None


def chromium(width: int = 1600, height: int = 1000):
    """A Selenium WebDriver for a headless system Chromium; the caller quits it."""
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        raise BrowserMissing("selenium is not installed: pip install -e '.[test]'") from None
    binary, driver = find(CHROMIUM), find(DRIVER)
    if binary is None or driver is None:
        raise BrowserMissing("Chromium and chromedriver are needed: apt install chromium chromium-driver")
    os.environ.setdefault("SE_AVOID_STATS", "true")
    opts = webdriver.ChromeOptions()
    opts.binary_location = binary
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              f"--window-size={width},{height}", "--hide-scrollbars", "--force-device-scale-factor=1"):
        opts.add_argument(a)
    tmp = tempfile.mkdtemp(prefix="compass-eol-chromium-", dir=_short_temp())
    try:
        d = webdriver.Chrome(service=Service(executable_path=driver, env={**os.environ, "TMPDIR": tmp}), options=opts)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    d.quit = _and_remove(d.quit, tmp)
    # headless Chromium's window size is the window's, not the page's: the page gets exactly width x height
    d.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                      {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})
    return d


#: A Unix socket's path holds at most 107 bytes; Chromium's singleton socket is ~75 below the directory given.
SOCKET_ROOM = 32


def _short_temp() -> str:
    """The temporary directory, or /tmp where that one's path leaves no room for Chromium's socket."""
    base = tempfile.gettempdir()
    return base if len(base) <= SOCKET_ROOM or not os.path.isdir("/tmp") else "/tmp"


def _and_remove(quit_browser, tmp: str):
    """The driver's quit, then its temporary directory removed (whatever the quit raised)."""
    def quit_and_remove() -> None:
        try:
            quit_browser()
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return quit_and_remove
