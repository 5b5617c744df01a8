"""The 3-D page: self-contained, the expected scene, a real browser renders it; the live view."""

from __future__ import annotations

import base64
import os
import re
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import umsgpack

from handpose.io.scene import Scene
from handpose.io.viewer import export_html
from handpose.pipeline import solve
from tests.conftest import ROOT, run_cli

CHROMIUM = Path("/usr/lib/chromium/chromium")


def scene_paths(page: str) -> list[str]:
    """Decode every scene command embedded in a page and return the distinct paths it sets."""
    uris = re.findall(r'"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"', page)
    return sorted({umsgpack.unpackb(base64.b64decode(u))["path"] for u in uris})


@pytest.fixture(scope="module")
def pages(tmp_path_factory):
    """Pages of a hand + friction scene and of the paper's example without a hand."""
    d = tmp_path_factory.mktemp("pages")
    out = {}
    for key, scene in {
        "hand_friction": Scene(object="box", hand="allegro_right", mu=0.5, title="box"),
        "paper": Scene(object=str(ROOT / "examples" / "paper_block.toml")),
    }.items():
        path = d / f"{key}.html"
        info = export_html(solve(scene), str(path))
        out[key] = (path, info)
    return out


def test_page_is_self_contained(pages):
    """No script, style, image or link loads anything from http(s): all is inline or data:."""
    for path, _ in pages.values():
        page = path.read_text()
        for attr in re.findall(
            r'<(?:script|link|img|iframe|source)\b[^>]*\b(?:src|href)\s*=\s*"([^"]*)"', page
        ):
            assert not attr.startswith(("http:", "https:", "//")), attr
        assert "fetch(uri)" in page and "MeshCat.Viewer" in page


def test_scene_holds_object_contacts_forces_hand_and_cones(pages):
    """The hand + friction page draws the object, 3 contacts, 3 arrows, weight, markers, hand, cones."""
    path, info = pages["hand_friction"]
    paths = scene_paths(path.read_text())
    for expected in ("/meshcat/object", "/meshcat/com", "/meshcat/centroid", "/meshcat/vertical"):
        assert expected in paths
    assert sum(p.startswith("/meshcat/contacts/") for p in paths) == 3
    assert sum(p.startswith("/meshcat/forces/") and p.endswith("/shaft") for p in paths) == 3
    assert "/meshcat/weight/shaft" in paths
    assert sum(p.startswith("/meshcat/hand/") for p in paths) == 21  # every Allegro visual mesh
    assert sum(p.startswith("/meshcat/cones/") for p in paths) == 3
    assert "/Cameras/default/rotated/<object>" in paths
    assert path.stat().st_size < 5_000_000
    assert info.force_scale > 0


def test_paper_page_has_no_hand_and_no_cones(pages):
    """Without a hand or friction there are neither hand links nor cones."""
    paths = scene_paths(pages["paper"][0].read_text())
    assert not any(p.startswith(("/meshcat/hand/", "/meshcat/cones/")) for p in paths)
    assert sum(p.startswith("/meshcat/contacts/") for p in paths) == 3


def test_camera_frames_the_object_and_the_fingertips(pages):
    """The camera looks at the centre of the object and fingertips from a few framed radii."""
    for _, info in pages.values():
        distance = float(np.linalg.norm(info.camera - info.target))
        assert 2 * info.radius < distance < 4 * info.radius
        assert 0.4 * info.size < info.radius < 1.5 * info.size  # the object, not the whole hand
        assert np.linalg.norm(info.target) < info.size  # near the COM (the world origin)


def test_page_has_toggles_for_the_hand_and_the_cones(pages):
    """The legend holds checkboxes that show or hide the hand, the forces and the cones."""
    page = pages["hand_friction"][0].read_text()
    for part in ("hand", "forces", "cones"):
        assert f'data-path="{part}"' in page


def test_html_and_plot_from_the_cli(tmp_path):
    """--html and --plot write their files; the summary states the force scale."""
    r = run_cli(
        "solve", "--object", "egg", "--html", str(tmp_path / "e.html"), "--plot", str(tmp_path / "e.png")
    )
    assert r.returncode == 0, r.stderr
    assert "1 N = " in r.stdout and (tmp_path / "e.html").stat().st_size > 100_000
    assert (tmp_path / "e.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert r.stderr == ""


def test_unwritable_page_is_refused_before_solving(tmp_path):
    """An --html or --plot path in a missing folder is bad input (exit 2)."""
    for flag, name in (("--html", "x.html"), ("--plot", "x.png")):
        r = run_cli("solve", "--object", "box", flag, str(tmp_path / "missing" / name))
        assert r.returncode == 2 and "does not exist" in r.stderr
    r = run_cli("solve", "--object", "box", "--plot", str(tmp_path / "x.jpg"))
    assert r.returncode == 2 and "by the file's extension" in r.stderr


def _chromium_or_skip():
    if not CHROMIUM.exists():
        pytest.skip(
            "Debian's chromium is not installed (/usr/lib/chromium/chromium): apt-get install chromium"
        )
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed (pip install 'handpose[test]')")
    return sync_playwright


def _pixels(data_url: str) -> np.ndarray:
    import io

    from PIL import Image

    raw = base64.b64decode(data_url.split(",", 1)[1])
    return np.asarray(Image.open(io.BytesIO(raw)).convert("RGB"), dtype=np.int16)


@pytest.mark.browser
def test_page_renders_in_a_real_browser_offline(pages):
    """Headless chromium opens the page from file:// with the network blocked and draws the scene."""
    sync_playwright = _chromium_or_skip()
    args = [
        "--no-sandbox",
        "--use-angle=swiftshader",
        "--enable-unsafe-swiftshader",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
    ]
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=args, headless=True)
        try:
            for key, (path, _) in pages.items():
                page = browser.new_page(viewport={"width": 800, "height": 600})
                blocked, errors = [], []
                page.on("pageerror", lambda e, errors=errors: errors.append(str(e)))

                def route(r, blocked=blocked):
                    url = r.request.url
                    if url.startswith(("file:", "data:")):
                        r.continue_()
                    else:
                        blocked.append(url)
                        r.abort()

                page.route("**/*", route)
                page.goto(path.as_uri())
                page.wait_for_function(
                    "() => window.handposeApplied === window.handposeCommands", timeout=60_000
                )
                assert page.evaluate("window.handposeErrors") == []
                shown = _pixels(page.evaluate("() => viewer.capture_image()"))
                page.evaluate("() => { viewer.set_property(['meshcat'], 'visible', false); }")
                empty = _pixels(page.evaluate("() => viewer.capture_image()"))
                changed = (np.abs(shown - empty).sum(axis=2) > 30).mean()
                assert changed > 0.03, (key, changed)  # the scene covers a good part of the view
                assert blocked == [] and errors == [], (blocked, errors)
                page.close()
        finally:
            browser.close()


def test_live_view_serves_and_stops_on_ctrl_c():
    """`handpose view` prints a 127.0.0.1 URL that serves the viewer, and Ctrl-C stops it cleanly.

    Every wait is bounded (a reader thread feeds the output; nothing blocks on a pipe), and
    the whole process group is killed whatever happens, so the test cannot hang.
    """
    import queue
    import threading

    script = Path(sys.executable).parent / "handpose"
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "handpose.cli"]
    proc = subprocess.Popen(
        [*cmd, "view", "--object", "box"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    lines: queue.Queue = queue.Queue()

    def pump(stream, tag):
        for line in stream:
            lines.put((tag, line))
        lines.put((tag, None))

    readers = [
        threading.Thread(target=pump, args=(s, t), daemon=True)
        for s, t in ((proc.stdout, "out"), (proc.stderr, "err"))
    ]
    for r in readers:
        r.start()
    seen = {"out": [], "err": []}

    def read_until(pattern, seconds):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                tag, line = lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                break
            if line is None:
                continue
            seen[tag].append(line)
            m = re.search(pattern, line) if tag == "out" else None
            if m:
                return m
        return None

    try:
        m = read_until(r"handpose view: (http://127\.0\.0\.1:\d+/static/)", 120)
        assert m, f"no URL printed: {seen}"
        body = urllib.request.urlopen(m.group(1), timeout=10).read().decode()
        assert "meshcat" in body.lower()
        os.killpg(proc.pid, signal.SIGINT)
        assert read_until(r"handpose view: stopped", 60), f"not stopped: {seen}"
        assert proc.wait(timeout=30) == 0
        for r in readers:
            r.join(timeout=5)
        assert not any("Traceback" in line for line in seen["err"]), seen["err"]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


def test_a_solution_shows_itself_in_a_notebook():
    """Solution._repr_html_ is the self-contained page in an iframe (Jupyter displays it)."""
    import html

    sol = solve(Scene(object="box"))
    out = sol._repr_html_()
    assert out.startswith("<iframe srcdoc=") and "MeshCat.Viewer" in html.unescape(out)
