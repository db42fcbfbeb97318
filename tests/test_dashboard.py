"""The dashboard in a real browser (Debian's Chromium driven by Playwright, no browser
download): upload a sequence through the form, watch progress move, see a frame rendered."""

from __future__ import annotations

import base64
import os

import numpy as np
import pytest

from conftest import chromium
from service_harness import Service, sphere_files
from webhook_receiver import Receiver

CHROMIUM = chromium()
pytestmark = pytest.mark.needs("chromium")


def test_upload_watch_and_view(tmp_path):
    from playwright.sync_api import sync_playwright

    for name, data in sphere_files(shift=0.3, subdivisions=3):
        (tmp_path / name).write_bytes(data)
    # With an API key, as in production: every call the page makes must carry it. The
    # webhook's receiver fails its first answer, so the page shows a retried delivery.
    rx = Receiver(answers=(500, 204))
    svc = Service(tmp_path / "data", api_key="k3y",
                  webhook_secret="whsec_" + base64.b64encode(b"dashboard test").decode(),
                  webhook_hosts="127.0.0.1", webhook_backoff_s=0.2, webhook_poll_s=0.2)
    svc.start()
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(
                executable_path=CHROMIUM,
                args=["--no-sandbox", "--disable-gpu", "--use-gl=angle", "--use-angle=swiftshader",
                      "--enable-unsafe-swiftshader", "--disable-background-networking",
                      "--disable-component-update", "--no-first-run", "--disable-sync"])
            page = browser.new_page(viewport={"width": 1366, "height": 860})
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(svc.url + "/#/new")
            page.evaluate("localStorage.setItem('fourdeform-api-key', 'k3y')")
            page.set_input_files("#files", [str(tmp_path / "k0.ply"), str(tmp_path / "k1.ply")])
            page.select_option("#preset", "draft")
            page.fill("#budget", "10")
            page.fill("#webhook", rx.url)
            page.click("#submit")
            page.wait_for_url("**/#/seq/*", timeout=30_000)
            # Progress moves: the bar widens while training.
            page.wait_for_function(
                "() => parseFloat(document.querySelector('#job-bar').style.width) > 0",
                timeout=90_000)
            page.wait_for_selector("#job-status.ready", timeout=120_000)
            page.wait_for_selector("#viewer[data-loaded='true']", timeout=60_000)
            assert "0→1 given 642" in page.text_content("#job-matches")  # same vertex order
            # The sequence's defaults: meshes trained with matches are shown advected.
            assert page.input_value("#kind") == "advected"
            assert page.input_value("#up") == "y"
            # The webhook's deliveries: "ready" told, after one refused attempt somewhere.
            page.wait_for_function(
                """() => [...document.querySelectorAll('#webhooks tbody tr')].some((tr) =>
                       tr.cells[0].textContent === 'ready' && tr.cells[1].textContent === 'delivered')""",
                timeout=30_000)
            rows = page.eval_on_selector_all(
                "#webhooks tbody tr", "rs => rs.map((r) => [...r.cells].map((c) => c.textContent))")
            assert page.text_content("#webhook-url") == rx.url
            assert any(r[2] == "2" and r[3] == "HTTP 204" for r in rows), rows
            with page.expect_download(timeout=30_000) as download:
                page.click("#job-model")
            model_bytes = open(download.value.path(), "rb").read()
            with page.expect_download(timeout=60_000) as download:
                page.click("#job-animation")
            animation = open(download.value.path(), "rb").read()
            # three.js itself plays it: its loader finds one clip that spans the keyframes.
            played = page.evaluate("""async (b64) => {
                const { GLTFLoader } = await import("three/addons/loaders/GLTFLoader.js");
                const bytes = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
                const gltf = await new GLTFLoader().parseAsync(bytes.buffer, "");
                const clip = gltf.animations[0];
                let morphs = 0;
                gltf.scene.traverse((o) => { if (o.isMesh) morphs = o.morphTargetInfluences?.length ?? 0; });
                return { clips: gltf.animations.length, duration: clip.duration, morphs };
            }""", base64.b64encode(animation).decode())
            page.wait_for_timeout(500)
            png = page.locator("#viewer canvas").screenshot(path=str(tmp_path / "viewer.png"))
            shot_dir = os.environ.get("FOURDEFORM_SCREENSHOT_DIR")
            page.screenshot(path=os.path.join(shot_dir or str(tmp_path), "dashboard.png"))
            # The list shows the job as ready.
            page.goto(svc.url + "/#/")
            page.wait_for_selector("#jobs .badge.ready", timeout=10_000)
            browser.close()
        assert not errors, errors
        assert model_bytes.startswith(b"4DEFORM")
        assert animation.startswith(b"glTF")
        assert played["clips"] == 1 and abs(played["duration"] - 1.0) < 1e-6, played
        assert played["morphs"] == 30, played            # 31 frames at 30 fps over [0, 1]
        import io
        from PIL import Image
        img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
        background = np.median(img.reshape(-1, 3), axis=0)
        # The viewer's background is a soft gradient; the shape is saturated (orange: advected).
        shape = (np.abs(img - background).sum(-1) > 60).mean()
        assert shape > 0.01, f"only {shape:.2%} of the canvas differs from the background"
    finally:
        svc.stop()
        rx.close()
