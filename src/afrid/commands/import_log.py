"""``afrid import``: MegaLogViewer / TunerStudio ECU logs and ASAM MDF files to a signal table."""

from __future__ import annotations

import click

from ._common import handle_errors, info, output_option, refuse_terminal_stdout

__all__ = ["command"]

_EXAMPLE = """
\b
Example:
  afrid import drive.mlg --keep MAP,Gego,CLT -o drive.parquet
  afrid import run.msl --afr-stoich 14.7 --map fp=PW1 --rate 20 -o run.parquet
  afrid import bench.mf4 --map ne=nmot_w,tr=wdkba,fp=ti,lambda=lamsoni_w -o raw.parquet
  afrid import a.mlg b.mlg --keep all | duckdb -c "select * from read_parquet('/dev/stdin')"
"""


def _number(low: float, *, inclusive: bool):
    """A click callback: the option must be a finite number above (or at) ``low``."""

    def check(ctx, param, value):
        if value is None:
            return None
        ok = value >= low if inclusive else value > low
        if not (value == value and abs(value) != float("inf") and ok):
            rule = f">= {low:g}" if inclusive else f"> {low:g}"
            raise click.BadParameter(f"must be a finite number {rule}, got {value!r}")
        return value

    return check


def _import(logs, output, mapping, keep, afr_stoich, rate, max_gap, min_rpm, min_segment):
    from ..files import display_name, write_table
    from ..logs import parse_mapping, read_log, to_signals

    try:
        overrides = parse_mapping(mapping)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--map") from None
    refuse_terminal_stdout(output)
    raw = []
    for path in logs:
        log = read_log(path)
        info(
            f"{log.source}: {log.format}"
            f"{'' if log.version is None else f' v{log.version}'}, {log.n_records} records, "
            f"{len(log.channels)} channels, {len(log.markers)} markers"
            f"{', ' + log.header['signature'] if log.header.get('signature') else ''}"
        )
        raw.append(log)
    table = to_signals(
        raw, mapping=overrides, afr_stoich=afr_stoich, keep=keep, rate=rate,
        max_gap=max_gap, min_rpm=min_rpm, min_segment=min_segment,
    )
    meta = table.meta
    for entry in meta["logs"]:
        segs = entry["segments"]
        running = [s for s in segs if s["reason"] == "running"]
        held = sum(s["end"] - s["start"] for s in running)
        info(
            f"{entry['source']}: mapping "
            + ", ".join(f"{k}<-{v}" for k, v in entry["mapping"].items())
            + f"; {len(running)} running segment(s), {held:.1f} s usable; "
            + ", ".join(
                f"{sum(1 for s in segs if s['reason'] == r)} {r}"
                for r in ("gap", "engine-off", "short")
            )
        )
    rate_text = f"rate {meta['rate']:.6g} Hz" if meta["rate"] else "no rate (too few records)"
    info(f"{rate_text}, {len(table.frame)} rows -> {display_name(output)}")
    write_table(table.frame, output, kind="signals", meta=meta)


@click.command("import", epilog=_EXAMPLE)
@click.argument("logs", nargs=-1, required=True, metavar="LOG...")
@output_option()
@click.option("--map", "mapping", multiple=True, metavar="COL=CHANNEL",
              help="Use CHANNEL for column COL (ne, tr, fp, lambda, afr, maf); repeatable or "
                   "comma-separated, e.g. --map ne=RPM,fp=PW1.")
@click.option("--keep", multiple=True, metavar="NAMES",
              help="Original channels to keep under their log names, comma-separated, or "
                   "'all'.")
@click.option("--afr-stoich", type=float, default=None, metavar="AFR",
              callback=_number(0.0, inclusive=False),
              help="Compute lambda = AFR / AFR_STOICH from the AFR channel (e.g. 14.7).")
@click.option("--rate", type=float, default=None, metavar="HZ",
              callback=_number(0.0, inclusive=False),
              help="Sample rate of the table [Hz]. Default: 1 / the median record interval, "
                   "rounded to the log's time resolution (1 ms for TunerStudio).")
@click.option("--max-gap", type=float, default=None, metavar="S",
              callback=_number(0.0, inclusive=False),
              help="Longest record interval interpolated across [s]. Default: 5 samples.")
@click.option("--min-rpm", type=float, default=300.0, show_default=True, metavar="RPM",
              callback=_number(0.0, inclusive=True),
              help="Below this engine speed the engine counts as off.")
@click.option("--min-segment", type=float, default=1.0, show_default=True, metavar="S",
              callback=_number(0.0, inclusive=True),
              help="Running stretches shorter than this get no segment number.")
@handle_errors
def command(logs, output, mapping, keep, afr_stoich, rate, max_gap, min_rpm, min_segment):
    """Import MegaLogViewer (.mlg) / TunerStudio (.msl, .csv) ECU logs and ASAM MDF bench
    files (.mf4, .mdf, .dat) as a signal table.

    Writes time (uniform, from 0), ne, tr, fp, lambda, the --keep channels and segment:
    the number of each usable stretch, -1 in logger gaps (values NaN there), with the engine
    off and in stretches shorter than --min-segment. The log's header, the channel mapping,
    units, markers, segments and the mends of its time stamps (a stale first record, a
    clock reset, repeated stamps: one warning each) go into the file's metadata. Progress
    goes to stderr.
    """
    _import(logs, output, mapping, keep, afr_stoich, rate, max_gap, min_rpm, min_segment)
