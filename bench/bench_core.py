"""Benchmark the core pipeline stage by stage on a 10k-face 'scanned' mesh.

Run: ``make bench`` or ``.venv/bin/python bench/bench_core.py``. Prints the median of
repeated runs of each stage (after imports), the whole ``handpose solve`` process, the
``import handpose`` time, and ratios against baselines measured in the same process:
projection against trimesh's closest-point query, the closed-form posture against the
numeric search.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import trimesh

from handpose.core.contacts import project_contacts
from handpose.core.grasp import build_grasp
from handpose.core.posture import optimal_posture
from handpose.geometry.objects import load_object
from handpose.io.report import to_json
from handpose.io.scene import Scene
from handpose.pipeline import Solution


def scanned_capsule(path: Path) -> Path:
    """A noisy capsule with about 10k faces, like a scan, written as PLY."""
    rng = np.random.default_rng(0)
    m = trimesh.creation.capsule(height=0.08, radius=0.03, count=[64, 80])
    m.vertices += rng.normal(scale=3e-4, size=m.vertices.shape)
    m.export(path)
    return path


def timed(fn, repeat: int = 30) -> tuple[float, object]:
    """Median wall time [s] of fn() over repeat runs, and its last result."""
    times = []
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def main() -> None:
    """Run the benchmark and print the figures."""
    tmp = Path(tempfile.mkdtemp())
    mesh_path = scanned_capsule(tmp / "scan.ply")
    contacts = np.array([[-0.031, 0.0, 0.01], [0.028, 0.016, 0.025], [0.028, -0.016, 0.02]])
    warnings.simplefilter("ignore")

    t_load, obj = timed(lambda: load_object(mesh_path, mass=0.3))
    t_proj, cs = timed(lambda: project_contacts(obj, contacts))
    t_grasp, grasp = timed(lambda: build_grasp(obj, cs))
    t_post, post = timed(lambda: optimal_posture(grasp))
    t_num, _ = timed(lambda: optimal_posture(grasp, method="numeric"), repeat=10)
    sol = Solution(Scene(object=str(mesh_path)), obj, cs, grasp, post, None)
    t_json, _ = timed(lambda: to_json(sol))
    t_tm, _ = timed(lambda: trimesh.proximity.closest_point(obj.hull, contacts))

    print(f"mesh: {len(obj.mesh.faces)} faces, hull {len(obj.hull.faces)} faces")
    print("stage                      median [ms]")
    rows = [
        ("load + hull + mass", t_load),
        ("projection (fcl)", t_proj),
        ("grasp", t_grasp),
        ("posture (closed form)", t_post),
        ("JSON", t_json),
    ]
    for name, t in rows:
        print(f"  {name:<24} {t * 1e3:9.3f}")
    total = sum(t for _, t in rows)
    print(f"  {'total after imports':<24} {total * 1e3:9.3f}   (target < 50 ms)")
    print(f"  {'posture (numeric)':<24} {t_num * 1e3:9.3f}   closed form is {t_num / t_post:.0f}x faster")
    print(
        f"  {'trimesh closest_point':<24} {t_tm * 1e3:9.3f}   baseline for projection: "
        f"ratio {t_tm / t_proj:.2f}x"
    )

    def run(args: list[str]) -> float:
        t = time.perf_counter()
        subprocess.run(args, check=True, capture_output=True)
        return time.perf_counter() - t

    script = Path(sys.executable).parent / "handpose"
    cli = [str(script)] if script.exists() else [sys.executable, "-m", "handpose.cli"]
    solve_args = [
        *cli,
        "solve",
        "--object",
        str(mesh_path),
        "--mass",
        "0.3",
        "--contacts",
        ";".join(",".join(str(v) for v in p) for p in contacts),
        "--json",
        str(tmp / "o.json"),
    ]
    t_proc = statistics.median(run(solve_args) for _ in range(5))
    t_imp = statistics.median(run([sys.executable, "-c", "import handpose"]) for _ in range(5))
    t_py = statistics.median(run([sys.executable, "-c", "pass"]) for _ in range(5))
    t_np = statistics.median(run([sys.executable, "-c", "import numpy"]) for _ in range(5))
    print(f"whole 'handpose solve' process: {t_proc * 1e3:.0f} ms")
    print(
        f"'import handpose': {t_imp * 1e3:.0f} ms (bare interpreter {t_py * 1e3:.0f} ms, "
        f"'import numpy' {t_np * 1e3:.0f} ms; target < 500 ms)"
    )


if __name__ == "__main__":
    main()
