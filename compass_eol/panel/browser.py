"""A headless Chromium for the panel's tests and screenshots: Debian's chromium through chromium-driver.

Selenium is told where both are, so it never looks for (or downloads) a
browser or a driver of its own.
"""

from __future__ import annotations

import os
import shutil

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
    d = webdriver.Chrome(service=Service(executable_path=driver), options=opts)
    # headless Chromium's window size is the window's, not the page's: the page gets exactly width x height
    d.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                      {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})
    return d
