"""How fast does `mapfly view` write the hall's run, and does the page open in Chromium in under 2 s and stay
responsive while playing its 20 drones?

Run: .venv/bin/python benchmarks/view_speed.py [--run RUN] [--repeat 3] [--play 5]
Without --run it flies the hall first (maps/hall_3d.yaml: plan → compile → the fast-forward simulator, about two
minutes) into out/bench/view_speed/. Then: `mapfly view` wall time and page size; in headless Chromium (Debian's
chromium through chromedriver, a fresh browser each time, 1400 × 900 window): the time from asking for the page
to its first drawn frame; while playing at 1× for --play s: frame intervals and the script time each frame
takes; and what turning the scene costs (redrawing the arena, boxes and every track, once per mouse move).
"""

from __future__ import annotations

import argparse
import itertools
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from _report import Report

ROOT = Path(__file__).resolve().parents[1]
MAPFLY = str(Path(sys.executable).with_name("mapfly"))
WINDOW = (1400, 900)


def fly_the_hall(out: Path) -> Path:
    """plan → compile → fast-forward flight of maps/hall_3d.yaml; returns the run folder."""
    import mapfly

    out.mkdir(parents=True, exist_ok=True)
    scene = ROOT / "maps" / "hall_3d.yaml"
    subprocess.run([MAPFLY, "plan", "--scene", str(scene), "-o", str(out / "hall.schedule")], check=True)
    subprocess.run([MAPFLY, "compile", "--scene", str(scene), str(out / "hall.schedule"), "-o", str(out / "bundle")],
                   check=True)
    shutil.rmtree(out / "run", ignore_errors=True)
    mapfly.simulate(out / "bundle", run_dir=out / "run")
    return out / "run"


def browser() -> Any:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = shutil.which("chromium") or "chromium"
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", f"--window-size={WINDOW[0]},{WINDOW[1]}"):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(options=options, service=Service(shutil.which("chromedriver") or "chromedriver"))


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", type=Path, help="a run folder to view (default: fly the hall first)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--play", type=float, default=5.0, help="seconds of playing measured")
    args = ap.parse_args()
    report = Report("view_speed")
    report.line(f"load average at the start {os.getloadavg()[0]:.1f} (the machine is shared; figures scale with it)")
    work = ROOT / "out" / "bench" / "view_speed"
    run = args.run or fly_the_hall(work)
    page = work / "hall.html"
    walls = []
    for _ in range(args.repeat):
        t = time.perf_counter()
        subprocess.run([MAPFLY, "view", str(run), "-o", str(page)], check=True, capture_output=True)
        walls.append(time.perf_counter() - t)
    report.line(f"mapfly view {run.name}: {page.stat().st_size / 1e6:.2f} MB page, best {min(walls):.2f} s, "
                f"median {statistics.median(walls):.2f} s (wall, whole command)")

    opens, firsts = [], []
    for _ in range(args.repeat):
        driver = browser()
        try:
            t = time.perf_counter()
            driver.get(page.as_uri())
            while not driver.execute_script("return !!(window.mapflyView && window.mapflyView.ready)"):
                time.sleep(0.01)
            opens.append(time.perf_counter() - t)
            firsts.append(driver.execute_script("return window.mapflyView.readyAt") / 1000)
        finally:
            driver.quit()
    report.line(f"open in Chromium ({WINDOW[0]}x{WINDOW[1]}): asked → first frame drawn best {min(opens):.2f} s, "
                f"median {statistics.median(opens):.2f} s, worst {max(opens):.2f} s (target < 2 s); page's own "
                f"navigation start → first frame median {statistics.median(firsts):.2f} s")

    driver = browser()
    try:
        driver.get(page.as_uri())
        drones = driver.execute_script("return JSON.parse(document.getElementById('scene-data').textContent)"
                                       ".drones.length")
        driver.execute_script("const v = window.mapflyView; v.setTime(0); v.frameTimes.length = 0;"
                              "v.drawTimes.length = 0; v.play()")
        time.sleep(args.play)
        stamps, draws = driver.execute_script("const v = window.mapflyView; v.pause();"
                                              "return [v.frameTimes.slice(), v.drawTimes.slice()]")
        gaps = [b - a for a, b in itertools.pairwise(stamps)]
        report.line(f"playing {drones} drones at 1x for {args.play:g} s: {len(gaps) / args.play:.0f} frames/s, frame "
                    f"interval median {statistics.median(gaps):.1f} ms, 95th percentile {pct(gaps, 0.95):.1f} ms, "
                    f"worst {max(gaps):.1f} ms; script time per frame median {statistics.median(draws):.2f} ms, "
                    f"worst {max(draws):.1f} ms")
        from selenium.webdriver.common.action_chains import ActionChains

        driver.find_element("id", "show-estimate").click()  # every track drawn: plan, estimate and truth
        driver.execute_script("const v = window.mapflyView; v.sceneTimes.length = 0; v.frameTimes.length = 0; v.play()")
        canvas = driver.find_element("id", "view")
        for _ in range(3):
            drag = ActionChains(driver).click_and_hold(canvas)
            for step in range(10):
                drag = drag.move_by_offset(20 if step < 5 else -20, 4)
            drag.release().perform()
        turns, stamps = driver.execute_script("const v = window.mapflyView; v.pause();"
                                              "return [v.sceneTimes.slice(), v.frameTimes.slice()]")
        gaps = [b - a for a, b in itertools.pairwise(stamps)]
        errors = [e["message"] for e in driver.get_log("browser") if e["level"] == "SEVERE"]
        errors += driver.execute_script("return window.mapflyErrors")
        report.line(f"load average now {os.getloadavg()[0]:.1f}")
        report.line(f"turning the scene while playing: {len(turns)} redraws of the arena, boxes and every track "
                    f"(plan, estimate, truth; script time), median {statistics.median(turns):.1f} ms, worst "
                    f"{max(turns):.1f} ms; frame interval meanwhile median {statistics.median(gaps):.1f} ms, worst "
                    f"{max(gaps):.1f} ms; script errors: {len(errors)}")
    finally:
        driver.quit()
    report.save()


if __name__ == "__main__":
    main()
