"""Simulation speed (issue 2): the network kernel against one scipy lfilter call.

Prints, in one run on this machine:
- in-process: 10^6 samples through both paths of the published model (median of 7 after
  warm-up) and one order-4 ``scipy.signal.lfilter`` on 10^6 samples (median of 7): target
  ratio <= 10;
- CLI: ``afrid simulate`` on a 10^6-row file less its start-up (the same command on a
  10-row file), against the same lfilter figure: target ratio <= 20;
- ``afrid simulate --help`` wall time (best of 5): target <= 0.35 s.

Run: ``.venv/bin/python benchmarks/bench_simulate.py``
"""

from __future__ import annotations

import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
import pandas as pd
from scipy.signal import butter, lfilter

from afrid.modelfiles import write_network
from afrid.paper import published_network
from afrid.simulate import simulate

N = 1_000_000


def median_time(fn, repeat=7):
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def inputs(n, seed=0):
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    # an operating point that moves every sample (no caching helps), across the whole grid
    ne = 1500 + 500 * np.sin(k / 5000) + rng.normal(0, 20, n)
    tr = 6.5 + 2.5 * np.sin(k / 700) + rng.normal(0, 0.3, n)
    fp = 4.0 + 0.4 * np.sign(np.sin(k / 37))
    return pd.DataFrame({"time": k * 0.1, "ne": ne, "tr": tr, "fp": fp})


def afrid_cli() -> list[str]:
    exe = shutil.which("afrid", path=os.path.dirname(sys.executable))
    return [exe] if exe else [sys.executable, "-m", "afrid.cli"]


def run_cli(args):
    t = time.perf_counter()
    subprocess.run(afrid_cli() + args, check=True, capture_output=True)
    return time.perf_counter() - t


def main() -> None:
    net = published_network()
    frame = inputs(N)
    ne, tr, fp = (frame[c].to_numpy() for c in ("ne", "tr", "fp"))
    b, a = butter(4, 0.2)
    t_lfilter = median_time(lambda: lfilter(b, a, tr))
    t_net = median_time(lambda: simulate(net, ne, tr, fp))
    print(f"lfilter order 4, 1e6 samples:            {t_lfilter * 1e3:8.2f} ms")
    print(f"network, both paths, 1e6 samples:       {t_net * 1e3:8.2f} ms  "
          f"ratio {t_net / t_lfilter:5.1f} (target <= 10)")

    with tempfile.TemporaryDirectory() as tmp:
        model = os.path.join(tmp, "paper.parquet")
        write_network(net, model)
        big, small = os.path.join(tmp, "big.parquet"), os.path.join(tmp, "small.parquet")
        frame.to_parquet(big)
        frame.iloc[:10].to_parquet(small)
        out = os.path.join(tmp, "out.parquet")
        run_cli(["simulate", "--model", model, small, "-o", out])  # warm the numba cache
        # interleaved, best of 7 each: start-up varies by a few hundred ms on this machine
        t_small, t_big = math.inf, math.inf
        for _ in range(7):
            t_small = min(t_small, run_cli(["simulate", "--model", model, small, "-o", out]))
            t_big = min(t_big, run_cli(["simulate", "--model", model, big, "-o", out]))
        work = t_big - t_small
        print(f"CLI simulate, 10 rows (start-up):        {t_small * 1e3:8.1f} ms")
        print(f"CLI simulate, 1e6 rows:                  {t_big * 1e3:8.1f} ms")
        print(f"CLI simulate, 1e6 rows less start-up:    {work * 1e3:8.1f} ms  "
              f"ratio {work / t_lfilter:5.1f} (target <= 20)")
    t_help = min(run_cli(["simulate", "--help"]) for _ in range(5))
    print(f"afrid simulate --help:                   {t_help:8.3f} s   (target <= 0.35)")


if __name__ == "__main__":
    main()
