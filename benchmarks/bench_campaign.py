"""The whole campaign (issues 4 and 13): 18 fits, 2 assemblies, 2 validations, inspect, the
scenarios, the report.

Runs ``cli/campaign.sh`` on the bundled sample data into a temporary folder, with the
virtual environment's ``afrid`` first on PATH (so the fits run as one batch on ``JOBS=2``
processes), and prints the median wall and CPU time of 3 runs after a warm-up. Target
<= 12 s (moonshot <= 6 s); the issue measured 33 s before the batches.

Run: ``.venv/bin/python benchmarks/bench_campaign.py [RUNS]``
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

from _timing import time_command

ROOT = Path(__file__).resolve().parents[1]
TARGET, MOONSHOT = 12.0, 6.0


def main() -> None:
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    with tempfile.TemporaryDirectory() as tmp:
        env["OUT"] = tmp
        (t,) = time_command(["bash", str(ROOT / "cli" / "campaign.sh")], runs=runs, env=env)
        report = (Path(tmp) / "report.md").read_text()
    verdict = ("ok" if t.wall <= TARGET else "SLOW") + (
        ", moonshot ok" if t.wall <= MOONSHOT else "")
    print(f"campaign (18 fits, 2 assemblies, 2 validations, inspect, 2 scenarios, report): "
          f"{t}; target <= {TARGET:g} s: {verdict}; report {len(report.splitlines())} lines")


if __name__ == "__main__":
    main()
