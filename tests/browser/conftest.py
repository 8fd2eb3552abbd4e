"""What the browser tests share: one headless Debian Chromium per module (Playwright)."""

import pytest

from manway.server.view.browser_tour import ARGS, CHROMIUM


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()
