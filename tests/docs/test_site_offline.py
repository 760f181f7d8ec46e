"""The built site works offline, from file:// (CI builds it with `mkdocs build --strict`
before the tests; without a built site these tests are skipped).

Checked in the built HTML: no script, stylesheet, font or image from another host; and in
Debian's Chromium, driven by Selenium with no network needed: a page opened from the file
system finds its search results (the theme runs its search in a Worker, which file://
pages cannot start; `docs/assets/javascripts/iframe-worker-local.js` stands in) and shows
the equations as MathML.
"""

from __future__ import annotations

import re
import shutil
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SITE = REPO / "site"
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
DRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"

pytestmark = pytest.mark.skipif(
    not (SITE / "index.html").exists(), reason="no built site (mkdocs build --strict)"
)

# what a page loads (not what it links to): <script src>, <link href> of styles/icons/fonts,
# <img src>, CSS @import and url(...)
LOADS = re.compile(
    r"<script[^>]+src=\"([^\"]+)\"|<link[^>]+href=\"([^\"]+)\"|<img[^>]+src=\"([^\"]+)\""
    r"|@import\s+url\(([^)]+)\)|url\((?:'|\")?(https?:[^)'\"]+)",
    re.I,
)


def test_no_page_loads_anything_from_another_host():
    pages = sorted(SITE.rglob("*.html")) + sorted(SITE.rglob("*.css"))
    assert len(pages) > 20
    external = []
    for page in pages:
        for m in LOADS.finditer(page.read_text(encoding="utf-8", errors="replace")):
            url = next(g for g in m.groups() if g)
            if re.match(r"(?:https?:)?//", url):
                external.append((page.relative_to(SITE), url))
    assert not external, external[:10]


@pytest.fixture(scope="module")
def browser():
    if not (Path(CHROMIUM).exists() and Path(DRIVER).exists()):
        pytest.skip("needs Debian's chromium and chromium-driver")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              "--window-size=1300,900", "--no-first-run", "--disable-extensions"):  # fmt: skip
        opts.add_argument(a)
    drv = webdriver.Chrome(service=Service(executable_path=DRIVER), options=opts)
    drv.set_page_load_timeout(30)
    yield drv
    drv.quit()


def test_search_works_from_the_file_system(browser):
    from selenium.webdriver.common.by import By

    browser.get((SITE / "tutorials" / "imaging.html").as_uri())
    browser.execute_script("document.getElementById('__search').click()")
    browser.find_element(By.CSS_SELECTOR, "input.md-search__input").send_keys("dead time")
    deadline = time.monotonic() + 30
    titles: list[str] = []
    while time.monotonic() < deadline and not titles:
        time.sleep(0.3)
        items = browser.find_elements(By.CSS_SELECTOR, ".md-search-result__item h1")
        titles = [e.text for e in items]
    assert "The method: flux probing" in titles, titles


def test_the_method_page_shows_mathml(browser):
    browser.get((SITE / "how-it-works" / "method.html").as_uri())
    count = "return document.querySelectorAll(arguments[0]).length"
    n = browser.execute_script(count, "math")
    blocks = browser.execute_script(count, "math[display=block]")
    assert n >= 40 and blocks >= 8, (n, blocks)
    # MathML is laid out (a fraction has height), not shown as raw TeX
    box = "return document.querySelector('mfrac').getBoundingClientRect().height"
    h = browser.execute_script(box)
    assert h > 10
    assert "\\frac" not in browser.find_element("tag name", "article").text
