"""The replay page: `evaluate --json --record`, `rise-formation replay`, and the page in headless Chromium."""

from __future__ import annotations

import json
import os
import re
import shutil

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env import cli
from rise_formation_env.bench.evaluation import EvaluationResult
from rise_formation_env.report.replay import RECORDING_KEY, record_episodes, replay_html

SCEN = "paper_scenario2"
CYCLES = 600  # 0.6 s


@pytest.fixture(scope="module")
def run_json(tmp_path_factory):
    """An `evaluate --json --record` result of two seeds (the command a user runs)."""
    path = tmp_path_factory.mktemp("replay") / "run.json"
    code = cli.main(["evaluate", "--scenario", SCEN, "--controller", "nn_rise", "--variant", "stabilised_high_gain",
                     "--seeds", "0-1", "--max-cycles", str(CYCLES), "--json", str(path), "--record",
                     "--record-rate", "50", "--quiet"])
    assert code == 0
    return path


def test_record_samples_the_history_at_the_rate():
    res = rfe.evaluate("nn_rise", SCEN, [4], "stabilised_high_gain", pose_stride=1, max_cycles=300)
    h = res.histories[0]
    rec = record_episodes(res.histories, res.seeds, rfe.load_scenario(SCEN, max_cycles=300), rate_hz=20.0)
    json.dumps(rec, allow_nan=False)                     # plain JSON
    ep = rec["episodes"][0]
    assert ep["seed"] == 4 and rec["rate_hz"] == 20.0
    assert len(ep["t"]) == 7                             # 0.3 s at 20 Hz, both ends included
    assert rec["robots"] == list(h.robots) and rec["followers"] == list(h.followers)
    from rise_formation_env.sim.formation import build_graph

    g = build_graph(rfe.load_scenario(SCEN).formation)
    expect = [(h.robots.index(n), h.robots.index(g.names[p])) for n, p in zip(g.names, g.parent) if p >= 0]
    assert sorted(map(tuple, rec["links"])) == sorted(expect) and len(expect) == 5
    cols = [h.robots.index(f) for f in h.followers]
    for k, t in enumerate(ep["t"]):
        i = int(np.argmin(np.abs(h.t - k / 20.0)))
        assert t == pytest.approx(k / 20.0, abs=1e-4)
        np.testing.assert_allclose(ep["pose"][k], h.pose[i], atol=5.1e-5)
        np.testing.assert_allclose(ep["separation_error"][k], h.separation_error[i, cols], atol=5.1e-5)
        np.testing.assert_allclose(ep["bearing_error"][k], h.bearing_error[i, cols], atol=5.1e-5)
    assert ep["desired"][0][0] is None and ep["reference"] is not None    # the root has no slot
    circles = np.array(ep["circles"])
    assert circles.shape == (7, 4, 2) and np.ptp(circles[:, 2:, :], axis=0).max() > 0  # moving circles move
    with pytest.raises(ValueError, match="rate_hz"):
        record_episodes(res.histories, res.seeds, SCEN, rate_hz=0)


def test_recorded_json_still_loads_as_a_result(run_json):
    blob = json.loads(run_json.read_text())
    assert blob[RECORDING_KEY]["format"] == "rise-formation-recording/1"
    assert [e["seed"] for e in blob[RECORDING_KEY]["episodes"]] == [0, 1]
    res = EvaluationResult.from_json(str(run_json))
    assert res.seeds == [0, 1] and res.controller == "nn_rise"


def test_page_is_self_contained(run_json, tmp_path):
    out = tmp_path / "replay.html"
    assert cli.main(["replay", str(run_json), "--out", str(out)]) == 0
    text = out.read_text()
    # no external resource: no src/href to a URL, no import, no fetch
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", text)
    assert "fetch(" not in text and "import " not in text.split("<script>", 1)[1]
    assert "<script>" in text and "<style>" in text
    data = text.split('<script id="replay-data" type="application/json">', 1)[1].split("</script>", 1)[0]
    assert json.loads(data)["recording"]["robots"] == ["L", "F1", "F2", "F3", "F4", "F5"]


def test_replay_without_recording_is_refused(tmp_path, capsys):
    res = rfe.evaluate("nn_rise", SCEN, [0], "stabilised_high_gain", max_cycles=20)
    p = tmp_path / "plain.json"
    res.to_json(p)
    with pytest.raises(ValueError, match="--record"):
        replay_html(json.loads(p.read_text()))
    assert cli.main(["replay", str(p), "--out", str(tmp_path / "x.html")]) == 2
    assert "--record" in capsys.readouterr().err
    assert cli.main(["evaluate", "--scenario", SCEN, "--record", "--max-cycles", "5"]) == 2  # --record needs --json


# ---------------------------------------------------------------------------
# The page in a real browser
# ---------------------------------------------------------------------------

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"


@pytest.fixture
def browser(tmp_path):
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed "
                                    '(pip install "rise-formation-env[browser-test]")')
    if not (os.path.exists(CHROMIUM) and os.path.exists(CHROMEDRIVER)):
        pytest.skip("Chromium and chromedriver are not installed (apt-get install chromium chromium-driver)")
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 f"--user-data-dir={tmp_path / 'chrome-profile'}", "--window-size=1400,1000"):
        opts.add_argument(flag)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    yield driver
    driver.quit()


def _color_pixels(png: bytes, hex_color: str, tol: int = 40) -> int:
    import io

    from PIL import Image

    im = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    rgb = np.array([int(hex_color[i:i + 2], 16) for i in (1, 3, 5)])
    return int(np.sum(np.all(np.abs(im - rgb) <= tol, axis=-1)))


def test_page_in_headless_chromium(run_json, tmp_path, browser):
    out = tmp_path / "replay.html"
    assert cli.main(["replay", str(run_json), "--out", str(out)]) == 0
    blob = json.loads(run_json.read_text())
    ep0 = blob[RECORDING_KEY]["episodes"][0]
    browser.get(out.as_uri())
    errors = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert errors == [], errors

    first = browser.execute_script("return window.replay.drawn()")
    assert first["frame"] == 0 and set(first["robots"]) == {"L", "F1", "F2", "F3", "F4", "F5"}
    # move the slider as a user would: set its value and fire the input event
    k = len(ep0["t"]) - 1
    browser.execute_script(
        "const s = document.getElementById('slider'); s.value = arguments[0];"
        "s.dispatchEvent(new Event('input', {bubbles: true}));", k)
    moved = browser.execute_script("return window.replay.drawn()")
    assert moved["frame"] == k
    assert browser.find_element("id", "time").text == f"t = {ep0['t'][k]:.2f} s"
    for name, i in (("L", 0), ("F1", 1), ("F4", 4)):
        a, b = first["robots"][name], moved["robots"][name]
        assert b["x"] - a["x"] > 2.0                     # 0.6 s at 5 m/s along +x
        assert b["px"] > a["px"]                          # and on the screen too
        assert (b["x"], b["y"]) == pytest.approx(tuple(ep0["pose"][k][i][:2]))
    # the error plots' cursor values are the recorded errors at that frame
    assert moved["separation_error"]["F2"] == pytest.approx(ep0["separation_error"][k][1])
    # per-robot toggle
    browser.find_element("id", "robot-F3").click()
    after = browser.execute_script("return window.replay.drawn()")
    assert "F3" not in after["robots"] and "F2" in after["robots"]
    browser.find_element("id", "robot-F3").click()
    # play advances the clock, pause stops it
    from selenium.webdriver.support.ui import Select

    Select(browser.find_element("id", "speed")).select_by_value("0.25")   # 12.5 samples per second
    browser.execute_script("window.replay.setFrame(0)")
    browser.find_element("id", "play").click()
    import time

    time.sleep(0.6)
    browser.find_element("id", "play").click()
    played = browser.execute_script("return window.replay.drawn()")["frame"]
    assert 0 < played < k
    time.sleep(0.3)
    assert browser.execute_script("return window.replay.drawn()")["frame"] == played

    browser.execute_script("window.replay.setFrame(arguments[0])", k // 2)
    png = browser.get_screenshot_as_png()
    (tmp_path / "replay.png").write_bytes(png)
    shot = os.environ.get("RFE_REPLAY_SCREENSHOT")
    if shot:
        with open(shot, "wb") as fh:
            fh.write(png)
    # every robot's disc colour is on the screenshot (the formation is drawn)
    for color in ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2"):
        assert _color_pixels(png, color) > 30, color
    assert [e for e in browser.get_log("browser") if e["level"] == "SEVERE"] == []
