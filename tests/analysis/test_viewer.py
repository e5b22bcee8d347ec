"""`mapfly view`: the scene data agree with the compiler's and the verdict's figures, the page is self-contained,
and in a real browser (Debian's headless Chromium through chromedriver) it renders, moves, turns, zooms and goes
to a mark in one click without a script error."""

from __future__ import annotations

import io
import json
import re
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from analysis.evaluate import FlownTrack, Mission, evaluate_flights
from analysis.reference import ScheduleIntent, TimeWarp
from analysis.runs import load_run
from analysis.verdict import judge_run
from analysis.viewer import bundle_view, load_view, sampled, unpacked, view_html
from core.model import Box, Scene
from formats.bundle import read_bundle
from mapfly import exitcodes
from mapfly.cli import main

CHROMIUM, CHROMEDRIVER = shutil.which("chromium"), shutil.which("chromedriver")
#: Size of the browser window (CSS px); the scene's canvas is right of the 300 px side panel, above the 40 px bar.
WINDOW = (900, 560)


@pytest.fixture(scope="module")
def run_dir(bundle_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The thesis bundle flown in the fast-forward simulator: logs of the estimate and truth/, as `go --sim`."""
    from uploader.fastflight import fly_bundle

    root = tmp_path_factory.mktemp("view") / "run"
    result, _, _ = fly_bundle(read_bundle(bundle_dir), run_dir=root)
    assert result.ok
    return root


def test_a_bundles_marks_are_the_compilers_figures(bundle_dir: Path) -> None:
    """The plan's closest approach and worst clearance, measured on the trajectories at the evaluation grid, are
    those the compiler verified exactly (manifest margins)."""
    bundle = read_bundle(bundle_dir)
    data = bundle_view(bundle)
    margins = bundle.manifest.margins
    pair, clear = data["marks"]["closest_pair"], data["marks"]["worst_clearance"]
    assert pair["separation"] == pytest.approx(margins.min_separation, abs=2e-3)
    assert clear["clearance"] == pytest.approx(margins.min_clearance, abs=2e-3)
    assert sorted(pair["drones"]) == [0, 1] and pair["source"] == clear["source"] == "plan"
    assert data["time"] == [0.0, bundle.duration]
    assert [d["name"] for d in data["drones"]] == [d.name for d in bundle.drones]
    assert all(d["estimate"] is None and d["pad"] is not None for d in data["drones"])


def test_a_runs_marks_are_its_verdicts(run_dir: Path) -> None:
    """A simulated run is drawn and marked on its truth, as `mapfly eval` judges it; every log is in the scene."""
    data = load_view(run_dir)
    truth = judge_run(run_dir).truth
    assert truth is not None and data["primary"] == "truth"
    pair, clear = data["marks"]["closest_pair"], data["marks"]["worst_clearance"]
    assert truth.closest_pair is not None and truth.closest_obstacle is not None
    assert (pair["time"], pair["distance"]) == (truth.closest_pair.time, truth.closest_pair.distance)
    assert (clear["time"], clear["clearance"]) == (truth.closest_obstacle.time, truth.closest_obstacle.distance)
    run = load_run(run_dir)
    first = min(float(f.t[0]) for f in (*run.flights, *run.truth))
    last = max(float(f.t[-1]) for f in (*run.flights, *run.truth))
    assert data["time"] == [round(first, 3), round(last, 3)]
    assert all(d["estimate"] is not None and d["truth"] is not None for d in data["drones"])
    assert data["verdict"][0].startswith(("SAFE", "UNSAFE"))


def test_a_drone_that_did_not_fly_has_only_its_plan(run_dir: Path, tmp_path: Path) -> None:
    """A run of a subset (the other drones grounded, no log): the grounded drone keeps its plan, nothing flown."""
    root = tmp_path / "subset"
    shutil.copytree(run_dir, root)
    meta = json.loads((root / "run.json").read_text())
    grounded = meta["drones"][1]
    (root / grounded["log"]).unlink()
    grounded["log"] = None
    (root / "run.json").write_text(json.dumps(meta))
    drones = load_view(root)["drones"]
    assert drones[1]["estimate"] is None and drones[1]["truth"] is None and drones[1]["plan"] is not None
    assert drones[0]["truth"] is not None


def test_an_obstacle_mark_names_its_box() -> None:
    """The worst clearance carries the index of the box it names, so the page can highlight that box."""
    warp = TimeWarp.identity(4.0)
    path = ScheduleIntent(np.array([[0, 4, 0, 0, 1, 2, 0, 1.0]]), warp)
    mission = Mission("A", path, path.path, np.array([2, 0, 1.0]), np.array([0.12, 0.12, 0.3]), 0.15)
    far, near = Box(np.array([0.0, 2.0, 0.0]), np.array([2.0, 3.0, 2.0])), Box(np.array([1.5, 0.4, 0.0]),
                                                                               np.array([2.5, 1.0, 2.0]))
    scene = Scene(Box(np.full(3, -10.0), np.full(3, 10.0)), (far, near))
    t = np.linspace(0, 4, 401)
    m = evaluate_flights([FlownTrack("A", t, path.position(t))], [mission], scene, 4.0)
    assert m.closest_obstacle is not None and m.closest_obstacle.box == 1 and "box 2" in m.closest_obstacle.what


def test_tracks_are_resampled_on_a_uniform_grid_to_the_millimetre() -> None:
    t = np.array([-1.0, -0.5, 1.0])
    p = np.array([[0.0, -2, 0.3], [1.0, -2, 0.3], [1.0, 1.0, 0.3]]) + 0.0004
    s = sampled(t, p, rate=2.0)
    xyz = unpacked(s)
    assert s["t0"] == -1.0 and s["dt"] == pytest.approx(0.5) and s["n"] == len(xyz) == 5
    want = np.array([[0, -2, .3], [1, -2, .3], [1, -1, .3], [1, 0, .3], [1, 1, .3]]) + 0.0004
    assert np.abs(xyz - want).max() <= 0.5e-3
    wide = unpacked(sampled(t, p * 100, rate=2.0))  # a 300 m span: steps of 300 m / 65535, still within half a step
    assert np.abs(wide[[0, 1, 4]] - p * 100).max() <= 0.5 * 300 / 65535 + 1e-9


def test_the_page_needs_no_network_and_keeps_its_data_inside_the_script(bundle_dir: Path) -> None:
    """Nothing is loaded from anywhere (no src, href or url() outside the page), the data round-trip, and a name
    holding a closing script tag cannot end the data block."""
    data = bundle_view(read_bundle(bundle_dir))
    data["title"] = "evil </script><script>window.pwned = 1</script> <!--"
    page = view_html(data)
    assert not re.search(r"""(src|href)\s*=|url\(|@import|https?://""", page)
    assert page.count("</script>") == 3  # the error hook, the data and the renderer
    block = re.search(r'<script id="scene-data" type="application/json">(.*?)</script>', page, re.S)
    assert block is not None and json.loads(block.group(1)) == json.loads(json.dumps(data))


def test_mapfly_view_writes_the_page_and_prints_a_summary(capsys: pytest.CaptureFixture[str], bundle_dir: Path,
                                                          tmp_path: Path) -> None:
    out = tmp_path / "v.html"
    assert main(["view", str(bundle_dir), "-o", str(out), "--json"]) == exitcodes.OK
    summary = json.loads(capsys.readouterr().out)
    assert summary["html"] == str(out) and summary["kind"] == "bundle" and summary["drones"] == 2
    assert summary["bytes"] == out.stat().st_size and summary["closest_pair"]["source"] == "plan"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.html"]  # written atomically: no temporary left
    assert main(["view", str(bundle_dir), "-o", str(tmp_path / "v.png")]) == exitcodes.BAD_INPUT
    assert main(["view", str(tmp_path), "-o", str(out)]) == exitcodes.BAD_INPUT
    err = capsys.readouterr().err
    assert "expected an .html file name" in err and "expected a run folder (run.json) or a bundle" in err


# --- in the browser ------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """Headless Chromium driven through chromedriver (Debian's packages; `make browser` installs them)."""
    if CHROMIUM is None or CHROMEDRIVER is None:
        pytest.skip("headless Chromium is not installed: `make browser` installs Debian's chromium and "
                    "chromium-driver with apt-get (make test does it when apt-get is there)")
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is missing: pip install -e '.[dev]'")
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--hide-scrollbars",
                f"--window-size={WINDOW[0]},{WINDOW[1]}"):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(options=options, service=Service(CHROMEDRIVER))
    yield driver
    driver.quit()


def _open(browser: Any, page: Path, fragment: str = "") -> None:
    browser.get(page.as_uri() + (f"#{fragment}" if fragment else ""))
    browser.execute_script("return 0")  # any command waits for the page's load
    assert browser.execute_script("return window.mapflyView && window.mapflyView.ready") is True


def _canvas(browser: Any) -> np.ndarray:
    """The scene's canvas as an RGB array, after the next frame is drawn."""
    from PIL import Image

    browser.execute_async_script("requestAnimationFrame(() => requestAnimationFrame(arguments[0]))")
    shot = np.asarray(Image.open(io.BytesIO(browser.get_screenshot_as_png())).convert("RGB"))
    box = browser.execute_script("const r = document.getElementById('view').getBoundingClientRect();"
                                 "return [r.left, r.top, r.right, r.bottom].map(Math.round)")
    scale = shot.shape[1] / browser.execute_script("return window.innerWidth")
    x0, y0, x1, y1 = (int(v * scale) for v in box)
    return shot[y0:y1, x0:x1].astype(int)


def _errors(browser: Any) -> list[str]:
    logged = [e["message"] for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    return logged + list(browser.execute_script("return window.mapflyErrors"))


def _changed(a: np.ndarray, b: np.ndarray) -> float:
    """Share of the canvas' pixels that differ between two screenshots."""
    return float(np.mean(np.any(np.abs(a - b) > 8, axis=2)))


@pytest.fixture(scope="module")
def run_page(run_dir: Path) -> tuple[Path, dict[str, Any]]:
    """The run's page as `mapfly view` writes it, and its data."""
    page = run_dir.parent / "run.html"
    assert main(["view", str(run_dir), "-o", str(page)]) == exitcodes.OK
    return page, load_view(run_dir)


def test_the_page_renders_moves_turns_and_zooms_in_chromium(browser: Any, run_page: tuple[Path, dict[str, Any]]
                                                            ) -> None:
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.actions.wheel_input import ScrollOrigin

    page, data = run_page
    mid = data["duration"] / 2
    _open(browser, page, "t=0")
    start = _canvas(browser)
    inked = np.mean(np.any(start < 235, axis=2))
    colours = len(np.unique((start // 16) @ np.array([256, 16, 1])))  # distinct colours, 16 levels a channel
    assert inked > 0.02 and colours > 20, (inked, colours)  # not blank: arena, box, tracks, bodies
    browser.execute_script(f"window.mapflyView.setTime({mid})")
    assert _changed(start, _canvas(browser)) > 1e-3  # the drones moved
    browser.execute_script("window.mapflyView.setTime(0)")
    assert _changed(start, _canvas(browser)) == 0.0  # and back where they were: nothing else changed
    canvas = browser.find_element("id", "view")
    ActionChains(browser).drag_and_drop_by_offset(canvas, 120, 40).perform()
    turned = _canvas(browser)
    assert _changed(start, turned) > 0.05
    ActionChains(browser).scroll_from_origin(ScrollOrigin.from_element(canvas), 0, -400).perform()
    assert _changed(turned, _canvas(browser)) > 0.05  # zoomed in
    assert _errors(browser) == []


def test_a_mark_is_one_click_away_in_chromium(browser: Any, run_page: tuple[Path, dict[str, Any]]) -> None:
    page, data = run_page
    mark = data["marks"]["closest_pair"]
    _open(browser, page, "t=0")
    before = _canvas(browser)
    browser.find_element("css selector", '.mark[data-mark="closest_pair"]').click()
    assert browser.execute_script("return window.mapflyView.time()") == pytest.approx(mark["time"], abs=1e-9)
    assert _changed(before, _canvas(browser)) > 0.05  # the camera went to the pair
    shown = _canvas(browser)
    browser.find_element("css selector", "#drones li").click()  # only drone 1: the others fade
    assert _changed(shown, _canvas(browser)) > 1e-3
    browser.find_element("id", "play").click()
    moved = browser.execute_async_script(  # playing: the clock runs (polled, however loaded the machine is)
        f"const done = arguments[0], t0 = performance.now(); (function poll() {{"
        f" if (window.mapflyView.time() > {mark['time']} + 0.05 || performance.now() - t0 > 20000) done("
        f"window.mapflyView.time()); else setTimeout(poll, 20); }})()")
    assert moved > mark["time"] + 0.05
    assert _errors(browser) == []


def test_a_bundle_renders_in_chromium(browser: Any, bundle_dir: Path, tmp_path: Path) -> None:
    page = tmp_path / "bundle.html"
    page.write_text(view_html(bundle_view(read_bundle(bundle_dir))))
    _open(browser, page, "mark=worst_clearance")
    assert np.mean(np.any(_canvas(browser) < 235, axis=2)) > 0.02
    assert _errors(browser) == []
