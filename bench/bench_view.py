"""Benchmark the HTML export of a scene with the Allegro hand (time and size).

Run: ``make bench`` or ``.venv/bin/python bench/bench_view.py``. The baseline, measured in
the same process, is meshcat's own route: start its server, send the same scene, ask the
server for the static page.
"""

from __future__ import annotations

import contextlib
import io
import statistics
import tempfile
import time
import warnings
from pathlib import Path

from handpose.io.scene import Scene
from handpose.io.viewer import build_scene, export_html
from handpose.pipeline import solve


def main() -> None:
    """Run and print the figures."""
    warnings.simplefilter("ignore")
    sol = solve(Scene(object="box", hand="allegro_right", mu=0.5))
    out = Path(tempfile.mkdtemp()) / "scene.html"
    export_html(sol, str(out))  # warm the imports
    times = []
    for _ in range(5):
        t = time.perf_counter()
        export_html(sol, str(out))
        times.append(time.perf_counter() - t)
    ours = statistics.median(times)
    size = out.stat().st_size

    from meshcat.visualizer import Visualizer

    t = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()):
        vis = Visualizer()
    build_scene(vis, sol)
    page = vis.static_html()
    base = time.perf_counter() - t
    vis.window.server_proc.terminate()
    print("HTML export of the box in the Allegro hand (with friction cones):")
    mb = len(page.encode()) / 1e6
    print(f"  handpose (recording window, no server): {ours * 1e3:.0f} ms, {size / 1e6:.2f} MB", end="")
    print("  (targets < 2 s, < 5 MB)")
    print(f"  meshcat server + static_html (baseline): {base * 1e3:.0f} ms, {mb:.2f} MB")
    print(f"  ratio {base / ours:.1f}x")


if __name__ == "__main__":
    main()
