"""The whole campaign (issue 4): 18 fits, assembly, validation, plots, report.

Runs ``cli/campaign.sh`` on the bundled sample data into a temporary folder, with the
virtual environment's ``afrid`` first on PATH, and prints the wall time (target <= 60 s from
a warm virtual environment).

Run: ``.venv/bin/python benchmarks/bench_campaign.py``
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    with tempfile.TemporaryDirectory() as tmp:
        env["OUT"] = tmp
        t = time.perf_counter()
        subprocess.run(["bash", str(ROOT / "cli" / "campaign.sh")], check=True, env=env,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        elapsed = time.perf_counter() - t
        report = (Path(tmp) / "report.md").read_text()
    print(f"campaign (18 fits, 2 assemblies, 2 validations, inspect, report): {elapsed:.1f} s "
          f"(target <= 60 s); report {len(report.splitlines())} lines")


if __name__ == "__main__":
    main()
