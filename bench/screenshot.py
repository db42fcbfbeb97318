"""Make the README's dashboard picture: serve, upload two keyframes, train, screenshot.

    python -m bench.screenshot --data ../shared/data/human-5k --out docs/dashboard.png

Needs Debian's chromium (``scripts/ensure-debian.sh chromium chromium``) and the Playwright
Python package.
"""

from __future__ import annotations

import argparse
import json
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("../shared/data/human-5k"))
    ap.add_argument("--out", type=Path, default=Path("docs/dashboard.png"))
    ap.add_argument("--budget", type=float, default=45.0)
    args = ap.parse_args()
    keys = [args.data / "a_motion" / f"key_0{i}.ply" for i in (0, 1)]
    port = _port()
    url = f"http://127.0.0.1:{port}"
    data_dir = tempfile.mkdtemp(prefix="fourdeform-shot-")
    server = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", str(port),
                               "--data-dir", data_dir])
    try:
        for _ in range(120):
            try:
                if httpx.get(url + "/readyz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.5)
        manifest = {"times": [0.0, 0.5], "correspondences": "same_order",
                    "correspondence_fraction": 0.1, "options": {"budget_s": args.budget}}
        files = [("keyframes", (k.name, k.read_bytes())) for k in keys]
        sid = httpx.post(url + "/sequences", files=files,
                         data={"manifest": json.dumps(manifest)}, timeout=60).json()["id"]
        while httpx.get(f"{url}/sequences/{sid}").json()["status"] not in ("ready", "failed"):
            time.sleep(1)
        from playwright.sync_api import sync_playwright
        with sync_playwright() as pw:
            browser = pw.chromium.launch(
                executable_path=shutil.which("chromium"),
                args=["--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader",
                      "--enable-unsafe-swiftshader", "--disable-background-networking",
                      "--disable-component-update", "--no-first-run"])
            page = browser.new_page(viewport={"width": 1366, "height": 820})
            page.goto(url + "/")
            page.evaluate("localStorage.setItem('fourdeform-up', 'z')")  # the data is Z-up
            page.goto(f"{url}/#/seq/{sid}")
            page.reload()
            page.wait_for_selector("#viewer[data-loaded='true']", timeout=120_000)
            page.select_option("#kind", "advected")
            page.eval_on_selector("#t-slider", "(s) => { s.value = 0.25; s.dispatchEvent("
                                               "new Event('input')); }")
            page.wait_for_timeout(4000)
            args.out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(args.out))
            browser.close()
        print(f"wrote {args.out}")
    finally:
        server.terminate()
        server.wait(timeout=30)


if __name__ == "__main__":
    main()
