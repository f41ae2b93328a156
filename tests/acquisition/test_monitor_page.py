"""acquisition.monitor.page without a browser: the script addresses only elements the page has,
fills tables that have a body, loads nothing from elsewhere, never writes HTML from data, and
reads only what the monitor's state holds (the browser tests, test_monitor_page_browser.py,
render it in Chromium)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from acquisition.monitor.page import PAGE_CSS, PAGE_HTML, PAGE_JS
from acquisition.monitor.state import Monitor

from .monitoring import finished_folder

#: What the script calls with an element id first: its helpers and getElementById.
ID_CALLS = re.compile(r"(?:\b(?:set|fillRows|image)|\$)\('([A-Za-z0-9_-]+)'")


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    return finished_folder(tmp_path_factory)


def html_ids() -> list[str]:
    return re.findall(r'\bid="([^"]+)"', PAGE_HTML)


def test_every_element_the_script_addresses_is_on_the_page_once():
    ids = html_ids()
    assert len(ids) == len(set(ids)), sorted(i for i in ids if ids.count(i) > 1)
    used = set(ID_CALLS.findall(PAGE_JS))
    used |= set(re.findall(r"'(img-[a-z]+)'", PAGE_JS))  # the images, named in a table of (file, id)
    assert len(used) > 30 and used <= set(ids), sorted(used - set(ids))


def test_the_tables_the_script_fills_have_a_body():
    for table in re.findall(r"fillRows\('([a-z-]+)'", PAGE_JS):
        m = re.search(rf'<table id="{table}"[^>]*>.*?</table>', PAGE_HTML, re.S)
        assert m and "<tbody></tbody>" in m.group(0), table


def test_nothing_is_fetched_from_elsewhere_and_no_html_is_written_from_data():
    refs = re.findall(r'\b(?:src|href)="([^"]*)"', PAGE_HTML)
    assert sorted(refs) == ["/monitor.css", "/monitor.js"]  # the server's own routes: it works offline
    for text in (PAGE_HTML, PAGE_JS, PAGE_CSS):
        assert not re.search(r"https?://|//cdn|@import", text)
    for sink in ("innerHTML", "outerHTML", "insertAdjacentHTML", "document.write", "eval(", "new Function"):
        assert sink not in PAGE_JS, sink
    assert "textContent" in PAGE_JS


def test_the_script_reads_only_what_the_state_holds(finished):
    state = json.loads(Monitor(finished, refresh_s=0, heavy_s=0, heavy_share=0).state_json())
    read = set(re.findall(r"\bs\.([a-zA-Z_]+)", PAGE_JS)) - {"toFixed", "error"}  # secs(s): a number; error: below
    assert len(read) > 30 and read <= set(state), sorted(read - set(state))
    for key, name in (("rc", "reference_counts"), ("f", "fill"), ("c", "current")):
        fields = set(re.findall(rf"\b{key}\.([a-zA-Z_]+)", PAGE_JS))
        assert fields and fields <= set(state[name]), (name, sorted(fields - set(state[name])))
    for table, rows in (("references", "references"), ("readings", "last_readings"), ("runs", "runs")):
        call = re.search(rf"fillRows\('{table}', s\.{rows}\.map\(\(r\) => \[(.*?)\]\)\);", PAGE_JS, re.S)
        assert call, table
        fields = set(re.findall(r"\br\.([a-zA-Z_]+)", call.group(1)))
        assert fields and state[rows] and fields <= set(state[rows][0]), (table, sorted(fields - set(state[rows][0])))
    images = re.findall(r"\['([a-z]+\.(?:svg|png))', 'img-[a-z]+'\]", PAGE_JS)
    assert sorted(images) == sorted(state["images"])  # every drawing the state makes has its place


def test_the_error_state_has_what_the_script_shows_of_it(tmp_path):
    state = json.loads(Monitor(tmp_path, refresh_s=0).state_json())
    assert {"error", "folder", "poll_s", "version"} <= set(state) and "no campaign journal" in state["error"]
