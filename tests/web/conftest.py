"""Harness for the browser tests: a real Chromium, driven by Playwright, on the web map's page."""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import AsyncIterator
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from playwright.async_api import Page

CHROMIUM = os.environ.get("MAPOF_CHROMIUM", "/usr/bin/chromium")
"""The Chromium binary the browser tests drive (else ``chromium`` on PATH)."""


@pytest.fixture
def chromium() -> str:
    """The Chromium binary; under CI=true a missing browser fails instead of skipping."""
    path = CHROMIUM if os.path.exists(CHROMIUM) else shutil.which("chromium")
    try:
        import playwright  # noqa: F401
    except ImportError:
        path = None
    if path is None:
        message = f"no Chromium at {CHROMIUM} (or the playwright package is missing)"
        if os.environ.get("CI") == "true":
            pytest.fail(message + ": CI must run the browser test (.ci/run installs it)")
        pytest.skip(message)
    return path


@contextlib.asynccontextmanager
async def chromium_page(chromium: str, url: str) -> AsyncIterator[Page]:
    """A 1300×800 page at ``url`` (15 s default timeout); the browser is closed on leaving."""
    from playwright.async_api import async_playwright

    async with async_playwright() as runner:
        browser = await runner.chromium.launch(executable_path=chromium, args=["--no-sandbox"])
        try:
            page = await browser.new_page(viewport={"width": 1300, "height": 800})
            page.set_default_timeout(15_000)
            await page.goto(url)
            yield page
        finally:
            await browser.close()
