"""Speed of ``afrid import`` on the real 4 MB Speeduino drive log (target: at most 1 s).

Prints the decode time (``read_mlg``: header, descriptors, records, checksums, markers), the
full import in-process (decode + mapping + resampling + segments + Parquet write), and the
command end to end in a fresh interpreter (``afrid import``, start-up and imports included).
Best of ``--repeat`` runs.

    python benchmarks/bench_import.py [LOG] [--repeat 5]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "tests" / "data" / "mlg" / "long.mlg"


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log", nargs="?", default=str(DEFAULT))
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()

    from afrid.files import write_table
    from afrid.logs import read_mlg, to_signals

    path = Path(args.log)
    log = read_mlg(path)
    decode = _best(lambda: read_mlg(path), args.repeat)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.parquet"

        def full() -> None:
            table = to_signals([read_mlg(path)], keep="MAP,Gego,CLT")
            write_table(table.frame, out, kind="signals", meta=table.meta)

        whole = _best(full, args.repeat)
        cmd = [sys.executable, "-c", "from afrid.cli import main; main()", "import", str(path),
               "--keep", "MAP,Gego,CLT", "-o", str(out)]
        cli = _best(lambda: subprocess.run(cmd, check=True, capture_output=True), args.repeat)
    size = path.stat().st_size / 1e6
    print(f"{path.name}: {size:.2f} MB, {log.n_records} records, {len(log.channels)} channels, "
          f"{len(log.markers)} markers (best of {args.repeat})")
    print(f"decode (read_mlg)              {decode * 1e3:8.1f} ms  "
          f"({size / decode:.0f} MB/s)")
    print(f"full import, in process        {whole * 1e3:8.1f} ms  (decode, map, resample, "
          "segments, Parquet)")
    print(f"afrid import, fresh process    {cli * 1e3:8.1f} ms  (interpreter and imports "
          "included)")
    print(f"target 1000 ms: {'met' if cli <= 1.0 else 'MISSED'}")


if __name__ == "__main__":
    main()
