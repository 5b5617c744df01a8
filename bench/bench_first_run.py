"""The first command after an install is as fast as the second: measured in a fresh venv.

Run: ``make bench`` or ``.venv/bin/python bench/bench_first_run.py``. Creates a new virtual
environment in a temporary folder, installs handpose into it from this checkout (needs
PyPI, as ``make demo`` does), then times ``handpose solve --object box --mu 0.5 --hand
allegro_right`` twice, each in a new process. With a JIT compiler the first run would pay
for compiling; handpose has none, so the ratio is about 1 (the first run also reads the
files from a cold disk cache).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
COMMAND = ["solve", "--object", "box", "--mu", "0.5", "--hand", "allegro_right", "--quiet"]


def main() -> None:
    """Build the venv, install, time two runs, print the ratio."""
    with tempfile.TemporaryDirectory(prefix="handpose-fresh-") as tmp:
        env_dir = Path(tmp) / "venv"
        t = time.perf_counter()
        venv.create(env_dir, with_pip=True)
        pip = [str(env_dir / "bin" / "python"), "-m", "pip", "install", "-q"]
        subprocess.run([*pip, str(ROOT)], check=True)
        print(f"fresh venv with handpose installed in {time.perf_counter() - t:.0f} s")
        script = str(env_dir / "bin" / "handpose")
        times = []
        for _ in range(3):
            t = time.perf_counter()
            subprocess.run([script, *COMMAND], check=True, cwd=tmp)
            times.append(time.perf_counter() - t)
        first, second, third = times
        print(f"`handpose {' '.join(COMMAND)}`")
        print(f"  first run {first:.2f} s, second {second:.2f} s, third {third:.2f} s")
        print(f"  first / second = {first / second:.2f} (target <= 1.5)")


if __name__ == "__main__":
    sys.exit(main())
