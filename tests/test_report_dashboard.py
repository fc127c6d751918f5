"""The dashboard in a real headless Chromium: no console errors, the highlighted path is the tree module's decision
path for the frame's state, the keyboard shortcuts work, and a screenshot comes out."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from test_report_support import make_traces, sample_tree, shared_report
from treegen import tree as tree_mod
from treegen.report import build_report, plots
from treegen.report.browser import Browser, file_url, find_chromium

CHROMIUM = find_chromium()
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no Chromium-family browser on PATH (Debian: apt-get install "
                                                          "-y chromium; or set TREEGEN_CHROMIUM to its path)")
WIDTH, HEIGHT = 1400, 1000
ACTIVE_ROWS = "Array.from(document.querySelectorAll('#path-rows [data-node-id].active')).map(e => +e.dataset.nodeId)"
ACTIVE_MAP = "Array.from(document.querySelectorAll('#tree-map [data-node-id].active')).map(e => +e.dataset.nodeId)"


@pytest.fixture(scope="module")
def setup():
    return shared_report()


@pytest.fixture(scope="module")
def browser():
    with Browser(CHROMIUM, width=WIDTH, height=HEIGHT) as b:
        yield b


def expected_path(tree, traces, k):
    return [step["node"] for step in tree.decision_path(traces["tree_obs"][0][k])]


def shown(b):
    """What the page shows now, through its window API and its DOM."""
    return {"frame": b.evaluate("window.treegenDashboard.frame"),
            "api": b.evaluate("window.treegenDashboard.highlightedNodes()"),
            "rows": b.evaluate(ACTIVE_ROWS),
            "map": sorted(b.evaluate(ACTIVE_MAP)),
            "attr": b.evaluate("document.getElementById('dashboard').dataset.highlighted"),
            "attr_frame": b.evaluate("+document.getElementById('dashboard').dataset.frame")}


def assert_shows(b, tree, traces, k):
    want = expected_path(tree, traces, k)
    got = shown(b)
    assert got["frame"] == got["attr_frame"] == k
    assert got["api"] == got["rows"] == want
    assert got["map"] == sorted(want)
    assert got["attr"] == " ".join(map(str, want))


def a_frame_whose_path_changes_next(tree, traces):
    n = int(np.isfinite(traces["tree_act"][0]).sum())
    for k in range(n // 3, n - 12):
        if expected_path(tree, traces, k) != expected_path(tree, traces, k + 1):
            return k
    raise AssertionError("the test episode never changes leaf")


def test_dashboard_highlights_the_decision_path_of_the_frame(setup, browser, tmp_path):
    tree, traces, out = setup
    k = a_frame_whose_path_changes_next(tree, traces)
    browser.console.clear()
    browser.open(file_url(out / "dashboard.html", f"frame={k}"))
    assert_shows(browser, tree, traces, k)
    assert browser.evaluate("window.treegenDashboard.isPlaying()") is False  # a #frame link opens paused

    browser.press("ArrowRight", "ArrowRight", 39)  # a real key press, as the keyboard sends it
    assert_shows(browser, tree, traces, k + 1)
    browser.press("ArrowRight", "ArrowRight", 39, shift=True)
    assert_shows(browser, tree, traces, k + 11)
    browser.press("ArrowLeft", "ArrowLeft", 37)
    assert_shows(browser, tree, traces, k + 10)
    assert browser.evaluate("window.treegenDashboard.setFrame(3)") == 3
    assert_shows(browser, tree, traces, 3)
    browser.press("Home", "Home", 36)
    assert_shows(browser, tree, traces, 0)

    # the leaf row shows the tree's force, and the path rows read the tested values
    leaf_text = browser.evaluate("document.querySelector('#path-rows li.leaf-row').textContent")
    assert leaf_text.startswith("THEN force = ") and f"leaf {expected_path(tree, traces, 0)[-1]}" in leaf_text

    shot = browser.screenshot(tmp_path / "dashboard.png")
    with Image.open(shot) as im:
        assert im.size == (WIDTH, HEIGHT)
        assert np.asarray(im.convert("L")).std() > 10
    assert browser.console == []


def test_space_plays_and_pauses_once_even_on_a_focused_button(setup, browser):
    tree, traces, out = setup
    browser.open(file_url(out / "dashboard.html", "frame=0"))
    browser.evaluate("document.getElementById('play').focus()")
    browser.press(" ", "Space", 32)
    assert browser.evaluate("window.treegenDashboard.isPlaying()") is True
    browser.press(" ", "Space", 32)
    assert browser.evaluate("window.treegenDashboard.isPlaying()") is False
    k = browser.evaluate("window.treegenDashboard.frame")
    assert_shows(browser, tree, traces, k)
    # the scrubber drives the frame too
    browser.evaluate("(() => { const s = document.getElementById('scrubber'); s.value = '7';"
                     " s.dispatchEvent(new Event('input')); })()")
    assert_shows(browser, tree, traces, 7)
    assert browser.console == []


def test_playback_reaches_the_end_and_stops(setup, browser):
    tree, traces, out = setup
    browser.open(file_url(out / "dashboard.html"))  # no fragment: it starts playing
    n = int(np.isfinite(traces["tree_act"][0]).sum())
    assert browser.evaluate("window.treegenDashboard.isPlaying()") is True
    browser.evaluate("document.getElementById('speed').value = '4';"
                     "document.getElementById('speed').dispatchEvent(new Event('change'))")
    waited = browser.evaluate("new Promise(r => { const t0 = performance.now(); const w = () =>"
                              " !window.treegenDashboard.isPlaying() ? r('stopped') :"
                              " performance.now() - t0 > 20000 ? r('still playing') : setTimeout(w, 50); w(); })")
    assert waited == "stopped"
    assert_shows(browser, tree, traces, n - 1)
    assert browser.console == []


def test_hostile_names_render_as_text_with_no_errors(tmp_path, browser, monkeypatch):
    monkeypatch.setattr(plots, "draw_all", lambda *a, **k: {})  # the pages are under test here, not the figures
    tree = sample_tree()
    d = tree.to_dict()
    hostile = "</script><script>document.title='owned'</script><img src=x onerror=alert(1)>"
    d["features"][4]["name"] = hostile
    bad = tree_mod.from_dict(d)
    out = tmp_path / "r"
    build_report(bad, make_traces(bad, episodes=1, steps=40, n_fidelity=80), out)
    browser.console.clear()
    browser.open(file_url(out / "dashboard.html", "frame=2"))
    assert browser.evaluate("document.title") != "owned"
    rows = browser.evaluate("Array.from(document.querySelectorAll('#path-rows li'))"
                            ".map(e => e.textContent).join('\\n')")
    assert hostile in rows  # shown as the text it is
    browser.open(file_url(out / "index.html"))
    assert browser.evaluate("document.querySelectorAll('img[src=x]').length") == 0
    assert browser.console == []


def test_summary_page_loads_every_figure_with_no_errors(setup, browser):
    _, _, out = setup
    browser.console.clear()
    browser.open(file_url(out / "index.html"))
    images = browser.evaluate("Array.from(document.images).map(i => [i.getAttribute('src'), i.naturalWidth])")
    manifest = json.loads((out / "report.json").read_text())
    assert sorted(src for src, _ in images) == sorted(f"{n}.png" for n in manifest["figures"])
    assert all(width > 0 for _, width in images)
    assert browser.console == []


def test_docs_images_copies_the_figures_and_screenshots_the_dashboard(setup, tmp_path):
    from treegen.report.docs_images import SCREEN, write_docs_images

    _, _, out = setup
    written = write_docs_images(out, tmp_path / "img", frame=5)
    names = sorted(p.name for p in written)
    assert "dashboard.png" in names and "fidelity.png" in names and "decision_boundary.png" in names
    for p in written:
        if p.name != "dashboard.png":
            assert p.read_bytes() == (out / p.name).read_bytes()
    with Image.open(tmp_path / "img" / "dashboard.png") as im:
        assert im.size[0] == SCREEN[0] and im.size[1] >= 600


def test_affine_leaf_shows_its_law_and_each_contribution(browser):
    """At a step answered by an affine leaf the leaf row shows the law and a table of each term's contribution,
    the numbers the tree module computed for that step."""
    from test_report_support import shared_affine_report

    tree, traces, out = shared_affine_report()
    path = tree.decision_path(traces["tree_obs"][0][5])
    leaf = tree.nodes[path[-1]["node"]]
    assert leaf.is_affine
    browser.console.clear()
    browser.open(file_url(out / "dashboard.html", "frame=5"))
    assert_shows(browser, tree, traces, 5)
    text = browser.evaluate("document.querySelector('#path-rows li.leaf-row').firstChild.textContent")
    assert text.startswith(f"THEN force = {tree.leaf_formula(leaf.id)} = ")
    rows = browser.evaluate("Array.from(document.querySelectorAll('#path-rows table.law tr.term'))"
                            ".map(r => Array.from(r.cells).map(c => c.textContent))")
    assert [r[0] for r in rows] == [t["feature"] for t in path[-1]["law"]]
    fmt = "Number(%r).toPrecision(5)"
    assert [r[3] for r in rows] == [browser.evaluate(fmt % t["contribution"]) for t in path[-1]["law"]]
    assert browser.evaluate("document.querySelector('#path-rows table.law tr.sum').cells[3].textContent") == \
        browser.evaluate(fmt % path[-1]["unclipped"])
    assert browser.console == []
