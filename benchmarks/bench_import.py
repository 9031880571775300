"""Speed and memory of ``afrid import`` (issue 10 targets), medians of several runs.

Prints, each on its own line:

1. ``long.mlg`` (the real 4 MB Speeduino drive log): decode, full import in process, and
   ``afrid import`` in a fresh interpreter.
2. A 15 Hz Speeduino log of 15,000 records x 75 channels (about 2.5 MB, built from the
   vendored ``v2.mlg``'s header and records, re-timed at 66 ms): decode and full import in
   process. Target: within 0.3 s.
3. A big ``.mlg`` (default 1 GB, 1,100 channels, built here in chunks): peak memory (the
   process's maximum resident set, in a fresh interpreter) of an import with ``--keep`` of
   3 channels (target: at most 100 MB above the kept columns' size), and of ``--keep all``
   on a smaller file (``--all-mb``; target: at most 1.5x the file's size).
4. A 1-hour, 1 kHz, 10-channel ``.mf4`` (built with asammdf): import in process. Target:
   within 5 s.

    python benchmarks/bench_import.py [--repeat 5] [--big-mb 1024] [--all-mb 64] [--quick]
"""

from __future__ import annotations

import argparse
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
LONG = ROOT / "tests" / "data" / "mlg" / "long.mlg"
V2 = ROOT / "tests" / "data" / "mlg" / "v2.mlg"


class Timing(float):
    """A median wall time [s] that also carries the median CPU time of the same runs (this
    process and its children, every thread): on a shared machine the wall time moves with the
    others' load, the CPU time much less."""

    cpu: float

    def __new__(cls, wall: float, cpu: float) -> Timing:
        out = super().__new__(cls, wall)
        out.cpu = cpu
        return out

    def ms(self) -> str:
        return f"{self * 1e3:.1f} ms (CPU {self.cpu * 1e3:.1f} ms)"

    def s(self) -> str:
        return f"{self:.2f} s (CPU {self.cpu:.2f} s)"


def _cpu() -> float:
    import resource

    own, kids = (resource.getrusage(w) for w in (resource.RUSAGE_SELF,
                                                 resource.RUSAGE_CHILDREN))
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _median(fn, repeat: int) -> Timing:
    walls, cpus = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), _cpu()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(_cpu() - c0)
    return Timing(statistics.median(walls), statistics.median(cpus))


def _full(path: Path, out: Path, keep: str) -> None:
    import warnings

    from afrid.files import write_table
    from afrid.logs import read_log, to_signals

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        table = to_signals([read_log(path)], keep=keep)
    write_table(table.frame, out, kind="signals", meta=table.meta)


def bench_long(repeat: int, tmp: Path) -> None:
    from afrid.logs import read_mlg

    out = tmp / "long.parquet"
    decode = _median(lambda: read_mlg(LONG).load(["RPM", "TPS", "PW", "Lambda"]), repeat)
    whole = _median(lambda: _full(LONG, out, "MAP,Gego,CLT"), repeat)
    cmd = [sys.executable, "-c", "from afrid.cli import main; main()", "import", str(LONG),
           "--keep", "MAP,Gego,CLT", "-o", str(out)]
    cli = _median(lambda: subprocess.run(cmd, check=True, capture_output=True), repeat)
    print(f"long.mlg ({LONG.stat().st_size / 1e6:.2f} MB, 27616 records, 67 channels): "
          f"decode {decode.ms()}, full import {whole.ms()}, afrid import (fresh process) "
          f"{cli.ms()}")


def build_speeduino_15k(path: Path, n: int = 15_000, step: float = 0.066) -> None:
    """v2.mlg's header and descriptors, its records repeated to ``n``, Time re-stamped."""
    data = V2.read_bytes()
    data_start, stride = 92612, 160
    records = np.frombuffer(data, np.uint8, offset=data_start,
                            count=(len(data) - data_start) // stride * stride)
    records = records.reshape(-1, stride)
    out = np.resize(records, (n, stride)).copy()
    out[:, 4:8] = np.frombuffer(
        (np.arange(n) * step).astype(">f4").tobytes(), np.uint8).reshape(n, 4)
    out[:, -1] = out[:, 4:-1].sum(axis=1, dtype=np.uint32) % 256
    path.write_bytes(data[:data_start] + out.tobytes())


def bench_15k(repeat: int, tmp: Path) -> None:
    from afrid.logs import read_mlg

    path = tmp / "speeduino-15k.mlg"
    build_speeduino_15k(path)
    out = tmp / "15k.parquet"
    decode = _median(lambda: read_mlg(path).load(["RPM", "TPS", "PW", "Lambda"]), repeat)
    whole = _median(lambda: _full(path, out, "MAP,CLT,IAT"), repeat)
    every = _median(lambda: _full(path, out, "all"), repeat)
    print(f"15k x 75 .mlg ({path.stat().st_size / 1e6:.2f} MB, 15 Hz): decode "
          f"{decode.ms()}, full import (--keep 3) {whole.ms()}, (--keep all) {every.ms()}; "
          f"target 300 ms: {'met' if max(whole, every) <= 0.3 else 'MISSED'}")


def build_big_mlg(path: Path, size_mb: float, n_fields: int = 1100) -> tuple[int, int]:
    """A version 2 .mlg of about ``size_mb`` MB: Time, RPM, TPS, PW, Lambda and U08 / U16
    channels; written in chunks, so building it needs little memory."""
    types = [7, 2, 0, 2, 0] + [0 if k % 3 else 2 for k in range(n_fields - 5)]
    names = ["Time", "RPM", "TPS", "PW", "Lambda"] + [f"ch{k:04d}" for k in range(n_fields - 5)]
    units = ["s", "rpm", "%", "ms", ""] + [""] * (n_fields - 5)
    scales = [1.0, 1.0, 0.5, 0.001, 0.01] + [1.0] * (n_fields - 5)
    sizes = {0: 1, 2: 2, 7: 4}
    fmt = {0: "u1", 2: ">u2", 7: ">f4"}
    record_length = sum(sizes[t] for t in types)
    descriptors = b"".join(
        struct.pack(">B34s10sBffb34s", t, n.encode(), u.encode(), 0, s, 0.0, 3, b"")
        for t, n, u, s in zip(types, names, units, scales, strict=True))
    info = b'"bench build"\n"Capture Date: Mon Dec 14 12:00:00 UTC 2026"\x00'
    fields_at = 24
    info_start = fields_at + len(descriptors)
    data_start = info_start + len(info)
    header = struct.pack(">6shiIIHH", b"MLVLG\x00", 2, 0, info_start, data_start,
                         record_length, n_fields)
    stride = 4 + record_length + 1
    n = int(size_mb * 1e6 // stride)
    dtype = np.dtype([("block", "u1"), ("counter", "u1"), ("tick", ">u2")]
                     + [(f"f{k}", fmt[t]) for k, t in enumerate(types)] + [("crc", "u1")])
    assert dtype.itemsize == stride
    chunk = 20_000
    with open(path, "wb") as f:
        f.write(header + descriptors + info)
        for first in range(0, n, chunk):
            k = np.arange(first, min(first + chunk, n))
            rec = np.zeros(len(k), dtype=dtype)
            rec["counter"] = k % 256
            rec["tick"] = (k * 6600) % 65536
            rec["f0"] = k * 0.066
            rec["f1"] = 800 + (k * 7) % 3000
            rec["f2"] = (k % 200)
            rec["f3"] = 2000 + (k % 500)
            rec["f4"] = 80 + (k % 40)
            for j, t in enumerate(types[5:], start=5):
                rec[f"f{j}"] = (k + j) % (256 if t == 0 else 4096)
            raw = rec.view(np.uint8).reshape(len(k), stride)
            rec["crc"] = raw[:, 4:-1].sum(axis=1, dtype=np.uint32) % 256
            f.write(rec.tobytes())
    return n, n_fields


# VmHWM (the peak resident set of this process image; ru_maxrss would carry the parent's
# peak across exec), read after the imports and at the end
_PEAK = """
import sys, warnings
def hwm():
    line = next(x for x in open("/proc/self/status") if x.startswith("VmHWM"))
    return int(line.split()[1]) * 1024
from afrid.logs import read_log, to_signals
from afrid.files import write_table
import afrid.logs.mlg, pyarrow.parquet
base = hwm()
warnings.simplefilter("ignore")
table = to_signals([read_log(sys.argv[1])], keep=sys.argv[2])
write_table(table.frame, sys.argv[3], kind="signals", meta=table.meta)
kept = sum(table.frame[c].nbytes for c in table.frame.columns)
print(base, hwm(), kept, len(table.frame))
"""


def _peak(path: Path, keep: str, out: Path) -> tuple[float, float, float, int, float]:
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", _PEAK, str(path), keep, str(out)],
                          check=True, capture_output=True, text=True)
    seconds = time.perf_counter() - t0  # one run: the memory is the figure here
    base, peak, kept, rows = (float(x) for x in done.stdout.split())
    return base, peak, kept, int(rows), seconds


def bench_big(big_mb: float, all_mb: float, tmp: Path) -> None:
    path = tmp / "big.mlg"
    t0 = time.perf_counter()
    n, fields = build_big_mlg(path, big_mb)
    built = time.perf_counter() - t0
    size = path.stat().st_size
    base, peak, kept, rows, seconds = _peak(path, "ch0001,ch0500,ch1000", tmp / "big.parquet")
    above = (peak - base - kept) / 1e6
    print(f"big .mlg ({size / 1e6:.0f} MB, {n} records x {fields} channels, built in "
          f"{built:.0f} s), --keep 3 channels: {seconds:.1f} s, peak RSS {peak / 1e6:.0f} MB "
          f"(after imports {base / 1e6:.0f} MB; table {kept / 1e6:.0f} MB, {rows} rows): "
          f"{above:.0f} MB above the table; target 100 MB: "
          f"{'met' if above <= 100 else 'MISSED'}")
    path.unlink()
    small = tmp / "all.mlg"
    n, fields = build_big_mlg(small, all_mb)
    size = small.stat().st_size
    base, peak, kept, rows, seconds = _peak(small, "all", tmp / "all.parquet")
    ratio = (peak - base) / size
    print(f"--keep all on a {size / 1e6:.0f} MB .mlg ({n} records x {fields} channels): "
          f"{seconds:.1f} s, peak RSS {peak / 1e6:.0f} MB (after imports {base / 1e6:.0f} MB, "
          f"table {kept / 1e6:.0f} MB): {ratio:.2f}x the file above the imports; target "
          f"1.5x: {'met' if ratio <= 1.5 else 'MISSED'}")


def bench_mdf(repeat: int, tmp: Path, seconds: float = 3600.0) -> None:
    from asammdf import MDF, Signal

    path = tmp / "bench.mf4"
    t = np.arange(int(seconds * 1000)) * 1e-3
    mdf = MDF(version="4.10")
    names = ["nmot_w", "wdkba", "ti", "lamsoni_w", "mshfm_w"] + [f"aux{k}" for k in range(5)]
    units = ["1/min", "%", "us", "-", "g/s"] + ["V"] * 5
    base = [1500 + 0 * t, 5 + 0 * t, 3000 + 0 * t, 1 + 0 * t, 10 + 0 * t]
    mdf.append([Signal(np.asarray(v) + 1e-3 * np.sin(t), t, name=nm, unit=u)
                for nm, u, v in zip(names, units, base + [t * 0] * 5, strict=True)])
    mdf.save(path, overwrite=True)
    del mdf
    out = tmp / "mdf.parquet"
    mapping = {"ne": "nmot_w", "tr": "wdkba", "fp": "ti", "lambda": "lamsoni_w",
               "maf": "mshfm_w"}

    def run(keep) -> None:
        import warnings

        from afrid.files import write_table
        from afrid.logs import read_log, to_signals

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            table = to_signals([read_log(path)], mapping=mapping, keep=keep)
        write_table(table.frame, out, kind="signals", meta=table.meta)

    every = _median(lambda: run("all"), repeat)
    mapped = _median(lambda: run(()), repeat)
    print(f"{seconds / 3600:g} h x 1 kHz x 10 channels .mf4 ({path.stat().st_size / 1e6:.0f} "
          f"MB): import (read, map, resample, Parquet) --keep all {every.s()}, the 5 mapped "
          f"columns only {mapped.s()}; target 5 s: "
          f"{'met' if max(every, mapped) <= 5.0 else 'MISSED'}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--big-mb", type=float, default=1024.0)
    parser.add_argument("--all-mb", type=float, default=64.0)
    parser.add_argument("--quick", action="store_true",
                        help="small sizes (a 64 MB big log, a 6-minute MDF), for a smoke run")
    args = parser.parse_args()
    if args.quick:
        args.big_mb, args.all_mb, args.repeat = 64.0, 16.0, 3
    import os

    print(f"(medians of {args.repeat} runs; load average {os.getloadavg()[0]:.1f} on "
          f"{os.cpu_count()} cores)")
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        bench_long(args.repeat, tmp)
        bench_15k(args.repeat, tmp)
        bench_mdf(min(args.repeat, 3), tmp, 360.0 if args.quick else 3600.0)
        bench_big(args.big_mb, args.all_mb, tmp)


if __name__ == "__main__":
    main()
