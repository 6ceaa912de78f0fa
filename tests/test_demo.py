import json
import shutil

import numpy as np
import pytest

from activehof.cli import main
from activehof.planning.episode import first_reach


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> tuple[dict, object]:
    out = tmp_path_factory.mktemp("demo")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["demo", "--out", str(out), "--coverage", "0.6", "--json"]) == 0
    return json.loads(buf.getvalue().strip().splitlines()[-1]), out


def test_demo_runs_with_the_shipped_model(demo):
    result, tmp_path = demo
    rows = {r["planner"]: r for r in result["planners"]}
    assert set(rows) == {"active-hof", "active-hof-hull", "active-hof-depth", "oracle", "info-gain"}
    for row in rows.values():
        assert row["stopped_by"] in ("true", "cap")
        assert row["stopped_by"] == "cap" or row["coverage_true"] >= 0.6
    assert rows["active-hof"]["own_rule_view"] is not None  # it predicts its coverage
    assert rows["active-hof-depth"]["own_rule_view"] is not None
    assert rows["info-gain"]["own_rule_view"] is None  # it has no estimate
    assert (tmp_path / "coverage.png").is_file()
    assert (tmp_path / "active-hof" / "reconstruction.ply").is_file()


def test_first_reach():
    assert first_reach([0.3, 0.7, 0.9], 0.7) == 2
    assert first_reach([0.3, 0.5], 0.7) is None and first_reach(None, 0.5) is None


def _chromium() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        pytest.skip("no Chromium on this machine (Debian: apt-get install chromium; .ci/run "
                    "installs it)")
    pytest.importorskip("playwright.sync_api", reason="pip install playwright")
    return path


def _variance(png: bytes) -> float:
    import io

    from PIL import Image

    return float(np.asarray(Image.open(io.BytesIO(png)).convert("L"), float).var())


def test_the_demo_page_renders_in_a_real_browser_and_its_slider_changes_it(demo):
    """The episode page opened from disk (file://, no server, no network) in headless Chromium:
    a non-blank 3D canvas, a slider that changes the view, no console errors."""
    result, out = demo
    page_path = out / "episode.html"
    assert result["html"] == str(page_path) and result["html_bytes"] < 5 * 2**20
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=_chromium(), args=[
            "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
            "--disable-background-networking", "--disable-component-update", "--no-first-run"])
        page = browser.new_page(viewport={"width": 1200, "height": 800})
        errors: list[str] = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.route("http*://**", lambda route: (errors.append(f"network: {route.request.url}"),
                                                route.abort()))
        page.goto(page_path.as_uri())
        page.wait_for_selector("#view canvas", timeout=30000)
        page.wait_for_timeout(1000)
        first = page.locator("#view").screenshot()
        page.eval_on_selector("#step", "el => { el.value = el.max; "
                                       "el.dispatchEvent(new Event('input')); }")
        page.wait_for_timeout(1000)
        last = page.locator("#view").screenshot()
        status = page.inner_text("#status")
        browser.close()
    assert not errors, errors
    assert _variance(first) > 50 and _variance(last) > 50  # not blank
    assert first != last
    assert status.startswith("active-hof: view") and "of" in status
