"""Whole-process timing for the benchmarks: median wall and CPU seconds of several runs.

The machines are shared: wall time moves with the neighbours' load, CPU time (user + sys of
the finished child, from the kernel's accounting) much less. Both are printed, as medians,
with the spread of the wall times.
"""

from __future__ import annotations

import os
import resource
import shutil
import statistics
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["Timing", "time_command", "afrid_cli"]


@dataclass(frozen=True)
class Timing:
    wall: float  # median, s
    cpu: float  # median user + sys, s
    wall_min: float
    wall_max: float
    runs: int

    def __str__(self) -> str:
        return (f"{self.wall:7.3f} s wall (min {self.wall_min:.3f}, max {self.wall_max:.3f}), "
                f"{self.cpu:7.3f} s cpu, median of {self.runs}")


def afrid_cli() -> list[str]:
    """The virtual environment's ``afrid`` (the one beside this interpreter)."""
    exe = shutil.which("afrid", path=os.path.dirname(sys.executable))
    return [exe] if exe else [sys.executable, "-m", "afrid"]


def _once(cmd: Sequence[str], env: dict | None) -> tuple[float, float]:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(list(cmd), check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   env=env)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def time_command(*commands: Sequence[str], runs: int = 7, warmup: int = 1,
                 env: dict | None = None) -> list[Timing]:
    """Time each command ``runs`` times after ``warmup`` runs, interleaved (A B A B ...)."""
    for _ in range(warmup):
        for cmd in commands:
            _once(cmd, env)
    samples: list[list[tuple[float, float]]] = [[] for _ in commands]
    for _ in range(runs):
        for i, cmd in enumerate(commands):
            samples[i].append(_once(cmd, env))
    out = []
    for s in samples:
        walls = [w for w, _ in s]
        out.append(Timing(wall=statistics.median(walls), cpu=statistics.median(c for _, c in s),
                          wall_min=min(walls), wall_max=max(walls), runs=runs))
    return out
