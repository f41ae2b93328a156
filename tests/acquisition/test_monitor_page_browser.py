"""gonio monitor in a real browser: headless Chromium loads the page of a running campaign
(twice: the progress advances), of a finished and a processed folder and of a corrupt
journal, and takes a screenshot. Skipped when /usr/bin/chromium is not installed (CI
installs it: .ci/run)."""

from __future__ import annotations

import html
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from ..waiting import HANG_S
from .monitoring import PausedCampaign, finished_folder, serving

CHROMIUM = Path("/usr/bin/chromium")
pytestmark = pytest.mark.skipif(not CHROMIUM.exists(), reason="headless browser tests need /usr/bin/chromium "
                                                              "(apt-get install chromium; .ci/run installs it)")

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage", "--hide-scrollbars", "--mute-audio"]


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    return finished_folder(tmp_path_factory)


class Browser:
    """Fresh Chromium processes, each with its own profile under ``tmp``."""

    def __init__(self, tmp: Path):
        self.tmp, self.n = tmp, 0

    def _run(self, *args: str) -> subprocess.CompletedProcess:
        self.n += 1
        profile = self.tmp / f"profile-{self.n}"
        # the virtual time budget lets the page's first fetch and its images complete
        cmd = [str(CHROMIUM), *FLAGS, f"--user-data-dir={profile}", "--virtual-time-budget=4000", *args]
        proc = subprocess.run(cmd, capture_output=True, timeout=HANG_S)
        assert proc.returncode == 0, proc.stderr.decode(errors="replace")[-2000:]
        return proc

    def dom(self, url: str) -> str:
        return self._run("--dump-dom", url).stdout.decode()

    def screenshot(self, url: str, path: Path) -> Path:
        self._run(f"--screenshot={path}", "--window-size=1280,2000", url)
        return path


@pytest.fixture
def browser(tmp_path):
    return Browser(tmp_path)


def text_of(dom: str, element_id: str) -> str:
    m = re.search(rf'id="{element_id}"[^>]*>(.*?)</', dom, re.S)
    assert m, f"no #{element_id} in the page"
    return html.unescape(m.group(1)).strip()


def attribute(dom: str, element_id: str, name: str) -> str | None:
    tag = re.search(rf'<[^>]*id="{element_id}"[^>]*>', dom)
    assert tag, f"no #{element_id} in the page"
    m = re.search(rf'{name}="([^"]*)"', tag.group(0))
    return m.group(1) if m else None


def loaded_size(dom: str, element_id: str) -> tuple[int, int]:
    """The natural size of a loaded image, as the page's script records it."""
    got = attribute(dom, element_id, "data-loaded")
    assert got and got != "error", f"#{element_id} did not load: {got}"
    w, h = map(int, got.split("x"))
    return w, h


def test_the_page_of_a_running_campaign_follows_it(browser, tmp_path):
    folder = tmp_path / "run"
    with PausedCampaign(folder, pauses=(20, 28)) as run:
        run.wait(20)
        with serving(folder) as url:
            first = browser.dom(url)
            assert re.search(r'<body[^>]*data-state="running"', first)
            assert text_of(first, "progress").startswith("20 / 32 samples")
            assert text_of(first, "campaign") == "grey-test"
            assert "simulated grey" in text_of(first, "v-sample")
            assert "h:mm:ss" in text_of(first, "v-eta")
            assert min(loaded_size(first, "img-slices")) > 0
            assert int(re.search(r"(\d+) points in the plane", text_of(first, "values-basis")).group(1)) > 0
            assert min(loaded_size(first, "img-arms")) > 0 and min(loaded_size(first, "img-fill")) > 0
            assert re.search(r"<td>[-0-9.e]+ A ± [-0-9.e]+ \(2\)</td>", first)  # readings with their unit
            run.go_on(20)
            run.wait(28)
            second = browser.dom(url)
            assert text_of(second, "progress").startswith("28 / 32 samples")
            shot = browser.screenshot(url, tmp_path / "running.png")
            run.go_on(28)
    from PIL import Image

    with Image.open(shot) as im:
        im.load()
        assert im.size == (1280, 2000)
        pixels = np.asarray(im.convert("RGB"))
    assert pixels.std() > 10 and len(np.unique(pixels.reshape(-1, 3), axis=0)) > 50  # not blank


def test_a_finished_and_a_processed_folder_render(browser, finished, tmp_path):
    with serving(finished) as url:
        dom = browser.dom(url)
    assert re.search(r'<body[^>]*data-state="finished"', dom)
    assert text_of(dom, "progress").startswith("32 / 32 samples")
    assert text_of(dom, "v-eta") == "finished"
    assert "f_r from acquisition.reduction.reduce.load_samples" in text_of(dom, "values-basis")
    assert re.search(r'<section id="products-section" hidden', dom)

    from acquisition.products.process import ProcessSettings, process_folder

    processed = tmp_path / "processed"
    shutil.copytree(finished, processed)
    process_folder(processed, ProcessSettings(parametrization="standard", domain="linear"))  # one candidate: quick
    with serving(processed) as url:
        dom = browser.dom(url)
    assert not re.search(r'<section id="products-section" hidden', dom)
    figures = re.findall(r'<img[^>]*class="figure"[^>]*>', dom)
    assert len(figures) == len(list((processed / "products" / "figures").glob("*.png"))) > 0
    assert all(re.search(r'data-loaded="[1-9]\d*x[1-9]\d*"', f) for f in figures)
    assert text_of(dom, "choice")  # why this representation
    table = re.search(r'<table id="candidates".*?</table>', dom, re.S).group(0)  # the error table
    assert re.search(r"<tr><td>standard</td><td>linear</td>.*?<td>[0-9.e-]+</td>", table)


def test_a_corrupt_journal_gives_a_clear_page(browser, tmp_path):
    folder = tmp_path / "broken"
    folder.mkdir()
    (folder / "journal.sqlite").write_bytes(b"\x00garbage" * 512)
    with serving(folder) as url:
        dom = browser.dom(url)
    assert "not a readable campaign journal" in text_of(dom, "error")
    assert re.search(r'<body[^>]*data-state="error"', dom)
