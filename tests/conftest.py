"""Shared fixtures: where the real-recording corpus is, and how tests that need it skip or fail.

The corpus lives at ``../shared/data`` relative to the repository (override with ``PDRKIT_CORPUS``).
When it is absent, tests that need it skip with a clear reason, except under ``CI=true`` where a
missing corpus is a failure.  The real-browser helpers (:func:`chromium_driver`) skip the same way
when Debian's Chromium, its chromedriver or selenium are missing, and fail under ``CI=true``.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _corpus_dir() -> Path:
    env = os.environ.get("PDRKIT_CORPUS")
    if env:
        return Path(env)
    for cand in (REPO.parent / "shared" / "data", REPO.parent.parent / "shared" / "data"):
        if cand.is_dir():
            return cand
    return REPO.parent / "shared" / "data"


CORPUS = _corpus_dir()


def _missing(msg: str):
    """Skip a test whose corpus data is absent; under CI=true that is a failure."""
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(msg)
    pytest.skip(msg)


def corpus_path(rel: str) -> Path:
    """Path of a corpus recording; skips (or fails under CI=true) when it is missing."""
    p = CORPUS / rel
    if not p.exists():
        _missing(f"corpus recording {rel} not found under {CORPUS} (set PDRKIT_CORPUS)")
    return p


def truth(rel: str) -> dict:
    """The ``<name>.truth.json`` sidecar of a corpus recording."""
    p = corpus_path(rel)
    return json.loads((p.parent / (p.name + ".truth.json")).read_text())


@pytest.fixture
def corpus():
    if not CORPUS.is_dir():
        _missing(f"corpus folder {CORPUS} not found (set PDRKIT_CORPUS)")
    return CORPUS


# -- a real browser: Debian's headless Chromium through Selenium --------------------------------

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
#: No network: every host name (and address) resolves to nothing.
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--window-size=1400,1000", "--host-resolver-rules=MAP * ~NOTFOUND"]


def need_browser():
    """Skip (fail under CI=true) unless Chromium, its chromedriver and selenium are installed."""
    missing = [str(p) for p in (CHROMIUM, CHROMEDRIVER) if not p.exists()]
    try:
        import selenium  # noqa: F401
    except ImportError:
        missing.append("the selenium package")
    if missing:
        msg = (f"real-browser test needs {', '.join(missing)} (bash .ci/run installs Debian's chromium and "
               "chromium-driver)")
        if os.environ.get("CI", "").lower() == "true":  # CI must run it: a missing browser is a failure
            pytest.fail(msg)
        pytest.skip(msg)


def chromium_driver(*, offline: bool, page_load_timeout_s: float = 90.0):
    """A headless Chromium WebDriver with console and network logging.

    ``offline``: the DevTools network emulation blocks every request too (a page opened from a
    file); otherwise only name resolution is blocked (``CHROMIUM_ARGS``), except for 127.0.0.1, so
    a server on loopback is reachable and nothing else.  The caller quits it.
    """
    need_browser()
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = str(CHROMIUM)
    profile = tempfile.mkdtemp(prefix="pdrkit-chromium-")
    args = CHROMIUM_ARGS if offline else [a + ", EXCLUDE 127.0.0.1" if a.startswith("--host-resolver-rules")
                                          else a for a in CHROMIUM_ARGS]
    for a in args + [f"--user-data-dir={profile}"]:
        opts.add_argument(a)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL", "performance": "ALL"})
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
    driver.set_page_load_timeout(page_load_timeout_s)
    if offline:
        driver.execute_cdp_cmd("Network.enable", {})
        driver.execute_cdp_cmd("Network.emulateNetworkConditions",
                               {"offline": True, "latency": 0, "downloadThroughput": -1, "uploadThroughput": -1})
    return driver
