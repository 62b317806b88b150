"""The status page in a real headless Chromium (Debian's chromium, driven by Playwright):
50 camera tiles, a capture started from the page with live progress, and the skeleton
viewer drawing the joints of a finished sequence."""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from drivers.recording import complete_frames
from stc_service.api.app import create_app
from stc_service.jobs.events import JobEvent
from stc_service.settings import Settings
from stc_service.skeleton.sequence import SkeletonSequence
from tests.test_api_helpers import TOKEN, live_server, make_app, service, wait_for

pytestmark = pytest.mark.browser
REPO = Path(__file__).resolve().parent.parent
ARTIFACTS = REPO / "test-artifacts"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


@pytest.fixture
def browser_page() -> Iterator[object]:
    executable = shutil.which("chromium")
    if executable is None:
        pytest.skip("Debian's chromium is not installed (apt-get install -y chromium)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="pip install playwright")
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=executable, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1400, "height": 1100})
        try:
            yield page
        finally:
            browser.close()


def _click_when_enabled(page: Any, selector: str) -> None:
    """Click ``selector`` once the page enables it (a button stays disabled while the
    request it sent runs)."""
    page.wait_for_function(f"() => !document.querySelector('{selector}').disabled", timeout=20_000)
    page.click(selector)


def test_status_page_live_capture_and_viewer(browser_page: object, tmp_path: Path) -> None:
    page = browser_page
    settings = Settings(
        data_dir=tmp_path / "data",
        render_scale=0.0625,  # the sim-50 rig
        api_token=TOKEN,
        preview_nice=10,  # the shared test host runs other jobs at nice 10
    )
    app = create_app(settings)
    with live_server(app) as url:
        live_preview = service(app).captures.live_preview
        assert live_preview is not None  # on by default
        wait_for(lambda: live_preview.ready, 60)  # its worker starts with the service
        page.goto(url)  # type: ignore[attr-defined]
        tiles = page.locator(".camera-tile")  # type: ignore[attr-defined]
        assert tiles.count() == 50
        page.wait_for_function(  # type: ignore[attr-defined]
            "() => document.querySelector('#conn').textContent === 'live'", timeout=20_000
        )
        page.wait_for_function(  # type: ignore[attr-defined]
            "() => [...document.querySelectorAll('.camera-tile img')].filter("
            "i => i.complete && i.naturalWidth > 0).length === 50",
            timeout=60_000,
        )
        page.wait_for_function(  # type: ignore[attr-defined]
            "() => document.querySelector('.camera-tile').dataset.state === 'open'", timeout=20_000
        )
        # watch the progress text change without the page reloading
        page.evaluate("""() => {  // type: ignore
            window.__noReload = true;
            window.__progress = [];
            new MutationObserver(() => window.__progress.push(
                document.querySelector('#capture-progress').textContent))
              .observe(document.querySelector('#capture-progress'),
                       {childList: true, characterData: true, subtree: true});
        }""")
        # the live preview: record each preview skeleton the viewer draws while recording
        page.evaluate("""() => {  // type: ignore
            window.__previews = [];
            const c = document.querySelector('#viewer-canvas');
            new MutationObserver(() => {
                const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
                let lit = 0, moment = 0;
                for (let i = 0; i < d.length; i += 4) {
                    if (d[i] + d[i + 1] + d[i + 2] > 300) { lit++; moment += i / 4; }
                }
                window.__previews.push({index: c.dataset.previewIndex, lit, centre: moment / lit,
                    label: document.querySelector('#viewer-live').textContent});
            }).observe(c, {attributes: true, attributeFilter: ['data-preview-index']});
        }""")
        page.fill("#capture-token", TOKEN)  # type: ignore[attr-defined]
        page.select_option("#capture-action", "arm-stretch")  # type: ignore[attr-defined]
        page.fill("#capture-fps", "8")  # type: ignore[attr-defined]
        # a long take, stopped from the page once two frame sets were previewed (how soon
        # depends on the host's load: waited for, never timed)
        page.fill("#capture-seconds", "60")  # type: ignore[attr-defined]
        page.click("#capture-start")  # type: ignore[attr-defined]
        page.wait_for_function(  # type: ignore[attr-defined]
            "() => new Set(window.__previews.map(p => p.index)).size >= 2", timeout=180_000
        )
        page.click("#capture-stop")  # type: ignore[attr-defined]
        captures = service(app).captures
        wait_for(lambda: not captures.capturing, 60)
        previews = page.evaluate("window.__previews")  # type: ignore[attr-defined]
        assert len({p["index"] for p in previews}) >= 2, previews  # live, one by one
        assert all(p["lit"] > 50 for p in previews), previews  # a skeleton is drawn
        assert len({round(p["centre"]) for p in previews}) >= 2, previews  # and it moves
        assert all(p["label"].startswith(f"frame {p['index']} · ") for p in previews)
        assert all(p["label"].split(" · ")[1].endswith("s old") for p in previews)
        # then a take of eight frame sets, its progress live on the page
        page.evaluate("() => { window.__progress = []; }")  # type: ignore[attr-defined]
        page.fill("#capture-seconds", "1")  # type: ignore[attr-defined]
        _click_when_enabled(page, "#capture-start")
        page.wait_for_function(  # type: ignore[attr-defined]
            "() => document.querySelector('#capture-progress').textContent.startsWith('complete')",
            timeout=60_000,
        )
        progress = page.evaluate("window.__progress")  # type: ignore[attr-defined]
        counts = [p for p in progress if p.endswith("/ 8 frames")]
        assert len(set(counts)) >= 4, progress  # updates arrived one by one, live
        assert page.evaluate("window.__noReload") is True  # type: ignore[attr-defined]
        store = service(app).store
        records, total = store.list()  # newest first: the stopped take, then this one
        assert total == 2 and records[0].frames_captured == 8
        sid = records[0].id
        page.wait_for_selector(f'#sequences tr[data-sequence="{sid}"]')  # type: ignore[attr-defined]
        assert sid in page.text_content("#capture-progress")  # type: ignore[attr-defined]

        # the worker queue reports the finished skeleton; the page loads it by itself
        truth = json.loads((store.files.capture_dir(sid) / "ground_truth.json").read_text())
        pipeline = service(app).pipeline
        pipeline.on_event(
            JobEvent(
                "skeleton",
                sid,
                stage="final",
                skeleton=SkeletonSequence.from_dict({**truth, "stage": "final"}),
            )
        )
        pipeline.on_event(JobEvent("sequence_done", sid))
        canvas = "document.querySelector('#viewer-canvas')"
        page.wait_for_function(
            f"() => {canvas}.dataset.jointsDrawn === '20'",  # type: ignore[attr-defined]
            timeout=20_000,
        )
        lit = """() => {
            const c = document.querySelector('#viewer-canvas');
            const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
            let n = 0;
            for (let i = 0; i < d.length; i += 4) if (d[i] + d[i + 1] + d[i + 2] > 300) n++;
            return n;
        }"""
        before = page.evaluate(lit)  # type: ignore[attr-defined]
        assert before > 200  # bones and joints are on the canvas
        # orbit by dragging: the drawing changes
        box = page.locator("#viewer-canvas").bounding_box()  # type: ignore[attr-defined]
        page.mouse.move(box["x"] + 200, box["y"] + 200)  # type: ignore[attr-defined]
        page.mouse.down()  # type: ignore[attr-defined]
        page.mouse.move(box["x"] + 320, box["y"] + 230, steps=5)  # type: ignore[attr-defined]
        page.mouse.up()  # type: ignore[attr-defined]
        assert page.evaluate(lit) != before  # type: ignore[attr-defined]
        # play advances the frames; scrubbing sets one
        page.click("#viewer-play")  # type: ignore[attr-defined]
        page.wait_for_function(
            f"() => {canvas}.dataset.frame !== '0'",  # type: ignore[attr-defined]
            timeout=10_000,
        )
        page.click("#viewer-play")  # type: ignore[attr-defined]
        page.fill("#viewer-scrub", "5")  # type: ignore[attr-defined]
        page.wait_for_function(
            f"() => {canvas}.dataset.frame === '5'",  # type: ignore[attr-defined]
            timeout=5_000,
        )
        assert page.text_content("#viewer-frame") == "6 / 8"  # type: ignore[attr-defined]
        # the download buttons fetch the shown sequence in each export format
        bvh_href = page.get_attribute("#viewer-downloads a[data-format=bvh]", "href")  # type: ignore[attr-defined]
        bvh = httpx.get(f"{url}{bvh_href}")
        assert bvh.status_code == 200 and bvh.text.startswith("HIERARCHY")
        # the skeleton over a chosen camera's image of a chosen frame
        assert page.is_visible("#overlay-form")  # type: ignore[attr-defined]
        page.select_option("#overlay-camera", "cam25")  # type: ignore[attr-defined]
        page.fill("#overlay-frame", "99")  # type: ignore[attr-defined]
        page.click("#overlay-show")  # type: ignore[attr-defined]
        page.wait_for_function(  # type: ignore[attr-defined]
            "() => document.querySelector('#overlay-message').textContent.startsWith('404')",
            timeout=10_000,
        )
        assert "no frame 99" in page.text_content("#overlay-message")  # type: ignore[attr-defined]
        page.fill("#overlay-frame", "3")  # type: ignore[attr-defined]
        page.click("#overlay-show")  # type: ignore[attr-defined]
        page.wait_for_function(  # type: ignore[attr-defined]
            "() => { const i = document.querySelector('#overlay-image');"
            " return i.dataset.shown === 'cam25/3' && i.complete && i.naturalWidth === 128; }",
            timeout=10_000,
        )
        assert page.is_visible("#overlay-image")  # type: ignore[attr-defined]
        # a take whose frames failed: the row says why and links the failed frame's sheet
        stopped = records[1].id
        reason = "silhouettes disagree: the hull fell apart (0.41 m tall), 31 views miss the trunk"
        pipeline.on_event(
            JobEvent("frame_error", stopped, frame=1, stage="reconstruct", message=reason)
        )
        pipeline.on_event(JobEvent("failed", stopped, message="every frame failed"))
        link = f'#sequences tr[data-sequence="{stopped}"] a.contact-sheet'
        page.wait_for_selector(link, timeout=20_000)  # type: ignore[attr-defined]
        row = page.text_content(f'#sequences tr[data-sequence="{stopped}"]')  # type: ignore[attr-defined]
        assert f"frame 1 (reconstruct): {reason}" in row
        sheet_href = page.get_attribute(link, "href")  # type: ignore[attr-defined]
        assert sheet_href == f"/sequences/{stopped}/frames/1/contact-sheet"
        sheet = httpx.get(f"{url}{sheet_href}", timeout=120)
        assert sheet.status_code == 200 and sheet.content.startswith(b"\x89PNG")
        assert sheet.headers["x-stc-verdict"]
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "status-page.png"), full_page=True)  # type: ignore[attr-defined]


def test_the_stop_button_ends_a_take_under_the_csp(browser_page: object, tmp_path: Path) -> None:
    page = browser_page
    csp_errors: list[str] = []
    page.on(  # type: ignore[attr-defined]
        "console",
        lambda m: csp_errors.append(m.text) if "Content Security Policy" in m.text else None,
    )
    app = make_app(tmp_path)  # 4 cameras at 128x68
    with live_server(app) as url:
        page.goto(url)  # type: ignore[attr-defined]
        page.wait_for_function(  # type: ignore[attr-defined]
            "() => document.querySelector('#conn').textContent === 'live'", timeout=20_000
        )
        assert page.is_disabled("#capture-stop")  # type: ignore[attr-defined]
        page.fill("#capture-token", TOKEN)  # type: ignore[attr-defined]
        page.fill("#capture-seconds", "60")  # type: ignore[attr-defined]
        page.fill("#capture-fps", "15")  # type: ignore[attr-defined]
        page.click("#capture-start")  # type: ignore[attr-defined]
        store = service(app).store
        wait_for(lambda: store.list()[1] == 1 and store.list()[0][0].frames_captured >= 3, 60)
        _click_when_enabled(page, "#capture-stop")
        page.wait_for_function(  # type: ignore[attr-defined]
            "() => document.querySelector('#capture-message').textContent.startsWith('stopped')",
            timeout=30_000,
        )
        record = store.list()[0][0]
        assert record.status.value == "captured" and 3 <= record.frames_captured < 900
        kept = complete_frames(store.files.capture_dir(record.id))
        assert len(kept) == record.frames_captured
        assert f"{record.frames_captured} of 900" in page.text_content("#capture-message")  # type: ignore[attr-defined]
    assert csp_errors == []  # the page's scripts and styles all pass the policy
