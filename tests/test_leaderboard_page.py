"""The leaderboard page (``index.html``): self-contained, complete, sortable, in a real browser.

The browser tests drive Debian's ``chromium`` through ``chromium-driver`` and Selenium
(``.ci/run`` installs them where missing); they skip, saying why, only where no browser is
installed.
"""

from __future__ import annotations

import json
import re
import shutil
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from ieds_gym.evaluation.evaluator import PolicySpec, ZeroPolicy
from ieds_gym.evaluation.html import render_page
from ieds_gym.evaluation.report import run_leaderboard
from ieds_gym.evaluation.suite import NUISANCE, SuiteEntry
from ieds_gym.tasks.scenarios import condition1


class PFeedback:
    """-g (i_meas - i_ref) on d and q: a policy whose gain sets its rank."""

    def __init__(self, gain: float = 2.0):
        self.gain = gain

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.atleast_2d(observation)
        return np.clip(-self.gain * (obs[:, 0:2] - obs[:, 2:4]), -1, 1).astype(np.float32), state


# named condition1 so that the spectra figure is written (and embedded) too
SHORT_C1 = SuiteEntry("condition1", condition1(), NUISANCE, episode_duration=0.2,
                      metric_start=0.05)


@pytest.fixture(scope="module")
def board(tmp_path_factory) -> Path:
    """A real (tiny) leaderboard run: the page is written by ``run_leaderboard`` itself."""
    out = tmp_path_factory.mktemp("board")
    pols = [PolicySpec("none", ZeroPolicy, kind="reference", source="no compensation"),
            PolicySpec("qpmr_ffhc", PFeedback, kind="classical", source="stand-in reference"),
            PolicySpec("weak", lambda: PFeedback(0.5), kind="user", source="tests:weak"),
            PolicySpec("strong", lambda: PFeedback(6.0), kind="user", source="tests:strong")]
    run_leaderboard(pols, [SHORT_C1], [3, 4], out, progress=False)
    return out


class _Rows(HTMLParser):
    """Collects the first cell's data-v of every body row of the table with id ``table_id``."""

    def __init__(self, table_id: str):
        super().__init__()
        self.table_id, self.inside, self.in_body, self.first = table_id, False, False, False
        self.names: list[str] = []
        self.classes: dict[str, str] = {}
        self._cls = ""

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table":
            self.inside = a.get("id") == self.table_id
        elif self.inside and tag == "tbody":
            self.in_body = True
        elif self.in_body and tag == "tr":
            self.first, self._cls = True, a.get("class") or ""
        elif self.in_body and tag == "td" and self.first:
            self.names.append(a["data-v"])
            self.classes[a["data-v"]] = self._cls
            self.first = False

    def handle_endtag(self, tag):
        if tag == "table":
            self.inside = self.in_body = False


def _rows(page: str, table_id: str = "ranking") -> _Rows:
    p = _Rows(table_id)
    p.feed(page)
    return p


def test_page_is_written_self_contained_with_every_policy(board):
    page = (board / "index.html").read_text()
    js = json.loads((board / "leaderboard.json").read_text())
    policies = [o["policy"] for o in js["overall"]]
    assert sorted(_rows(page).names) == sorted(policies)
    assert sorted(_rows(page, "reduction").names) == sorted(policies)
    assert sorted(_rows(page, "entry-table-condition1").names) == sorted(policies)
    for p in policies:
        assert f'id="card-{p}"' in page
    # nothing fetched when viewed: no external URL, stylesheet link, import or remote script
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//)""", page)
    assert "<link" not in page and "@import" not in page and "url(" not in page
    imgs = re.findall(r'<img[^>]*src="([^"]+)"', page)
    assert len(imgs) == 2  # ranking.png and spectra_condition1.png, inline
    assert all(s.startswith("data:image/png;base64,") for s in imgs)


def test_bearing_table_is_the_markdown_one(board):
    """The page's bearing z-force per group shows the JSON's IQM and interval, row by row."""
    page = (board / "index.html").read_text()
    js = json.loads((board / "leaderboard.json").read_text())
    assert sorted(_rows(page, "bearing").names) == sorted(o["policy"] for o in js["overall"])
    table = page[page.index('id="bearing"'):]
    table = table[:table.index("</table>")]
    assert "<th>paper [N]</th>" in table
    for o in js["overall"]:
        m, lo, hi = (o[f"bearing_z_paper{k}"] for k in ("_iqm", "_ci95_low", "_ci95_high"))
        want = f"{m:.3f}" if lo == m == hi else f"{m:.3f} [{lo:.3f}, {hi:.3f}]"
        assert f'data-v="{m!r}">{want}</td>' in table
    md = (board / "leaderboard.md").read_text()
    for o in js["overall"]:  # the same figures in the Markdown's table
        assert f"{o['bearing_z_paper_iqm']:.3f} [" in md


def test_added_rows_are_marked(board):
    js = json.loads((board / "leaderboard.json").read_text())
    for o in js["overall"]:
        o["added"] = o["policy"] == "weak"
    page = render_page(js, board)
    r = _rows(page)
    assert "added" in r.classes["weak"] and "added" not in r.classes["strong"]
    assert 'class="card added" id="card-weak"' in page and "ranked in the published" in page


# ------------------------------------------------------------------ in a real browser ---
def _driver():
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        pytest.skip("selenium is not installed (pip install -e '.[dev]' installs it)")
    binary = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if not binary or not driver:
        pytest.skip("no chromium / chromedriver on PATH (apt-get install -y chromium "
                    "chromium-driver; .ci/run installs them where it can)")
    opts = webdriver.ChromeOptions()
    opts.binary_location = binary
    for a in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage",
              "--window-size=1400,1600"):
        opts.add_argument(a)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(driver), options=opts)


@pytest.fixture(scope="module")
def browser():
    d = _driver()
    yield d
    d.quit()


def _column(browser, table: str, col: int) -> list[str]:
    from selenium.webdriver.common.by import By

    return [tr.find_elements(By.TAG_NAME, "td")[col].get_attribute("data-v")
            for tr in browser.find_elements(By.CSS_SELECTOR, f"#{table} tbody tr")]


def test_page_in_chromium_renders_sorts_and_screenshots(board, browser):
    from selenium.webdriver.common.by import By

    browser.get((board / "index.html").as_uri())
    errors = [e for e in browser.get_log("browser") if e["level"] in ("SEVERE", "WARNING")]
    assert errors == []
    js = json.loads((board / "leaderboard.json").read_text())
    shown = [tr.find_element(By.TAG_NAME, "td").text.replace("new", "").strip()
             for tr in browser.find_elements(By.CSS_SELECTOR, "#ranking tbody tr")]
    assert sorted(shown) == sorted(o["policy"] for o in js["overall"])
    assert browser.execute_script(
        "return Array.from(document.images).every(i => i.complete && i.naturalWidth > 0)")

    heads = browser.find_elements(By.CSS_SELECTOR, "#ranking thead th")
    score_col = next(i for i, h in enumerate(heads) if h.text.startswith("score IQM"))
    first = _column(browser, "ranking", 0)  # ranked: descending score
    heads[score_col].click()  # ascending
    asc = [float(v) for v in _column(browser, "ranking", score_col)]
    assert asc == sorted(asc) and _column(browser, "ranking", 0) == first[::-1]
    heads[score_col].click()  # descending again
    assert _column(browser, "ranking", 0) == first
    heads[0].click()  # by name
    assert _column(browser, "ranking", 0) == sorted(first, key=str.lower)
    assert browser.get_log("browser") == []  # the clicks raised nothing

    shot = board / "index.png"
    browser.save_screenshot(str(shot))
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 20_000
