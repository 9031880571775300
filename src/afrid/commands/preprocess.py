"""``afrid preprocess``: anti-alias filter, down-sampling, steady state and Eq. 13 / 14."""

from __future__ import annotations

import click

from ._common import handle_errors, info, output_option, refuse_terminal_stdout

__all__ = ["command"]

_EXAMPLE = """
\b
Examples:
  afrid preprocess raw/OP1-air.parquet --op OP1 --path air -o OP1-air.parquet
  afrid preprocess campaign.parquet -o all.parquet        # stacked, with op and path columns
  afrid preprocess log.parquet --op OP2 --path fuel --steady 0 8 --ma-e 0.172 -o OP2-fuel.parquet
"""


@click.command("preprocess", epilog=_EXAMPLE)
@click.argument("raw", nargs=-1, required=True, metavar="RAW...")
@click.option("--op", default=None,
              help="Operating point label; needed for a log without an 'op' column, "
                   "selects one otherwise.")
@click.option("--path", type=click.Choice(["air", "fuel"]), default=None,
              help="Path of the experiment; needed for a log without a 'path' column.")
@click.option("--sample-time", type=float, default=None, metavar="T",
              help="Model sample time [s]. Default: the log's metadata, else 0.1.")
@click.option("--cylinders", type=int, default=None, help="Default: metadata, else 6.")
@click.option("--banks", type=int, default=None, help="Default: metadata, else 2.")
@click.option("--revs-per-cycle", type=int, default=None, help="Default: metadata, else 2.")
@click.option("--steady", type=float, nargs=2, default=None, metavar="START END",
              help="Steady window [s]. Default: the leading segment before the excited "
                   "command first changes.")
@click.option("--ma-e", type=float, default=None, metavar="X",
              help="Steady air mass [g/cyl]. Default: from maf over whole engine cycles.")
@click.option("--max-gap", type=float, default=0.02, show_default=True, metavar="S",
              help="Longest NaN gap in a measured channel (ne, lambda, maf) that is filled by "
                   "linear interpolation, with a warning; longer gaps are an error.")
@output_option()
@handle_errors
def command(raw, op, path, sample_time, cylinders, banks, revs_per_cycle, steady, ma_e,
            max_gap, output):
    """Filter and down-sample raw logs to the model sample time; masses by Eq. 13 / 14.

    Measured channels (ne, lambda, maf) pass a zero-phase FIR anti-alias filter and are
    sampled at t0 + kT; held commands (tr, fp) are averaged over each sample interval. The
    steady state (ne_e, tr_e, fp_e, lambda_e, ma_e, mf_e) goes to the metadata, ma (air) or
    mf (fuel) to a column: ma = ma_e lambda / lambda_e, mf = mf_e lambda_e / lambda.
    """
    refuse_terminal_stdout(output)
    from ..files import display_name, read_table, write_table
    from ..preprocess import merge, preprocess

    results = []
    for name in raw:
        table = read_table(name, kind="signals")
        m = table.meta
        kwargs = {
            "cylinders": cylinders if cylinders is not None else m.get("cylinders", 6),
            "banks": banks if banks is not None else m.get("banks", 2),
            "revs_per_cycle": (revs_per_cycle if revs_per_cycle is not None
                               else m.get("revs_per_cycle", 2)),
        }
        if "experiments" in m:
            raise click.ClickException(
                f"{table.source}: is already preprocessed (it has steady states in its "
                "metadata); give the raw log"
            )
        t = sample_time if sample_time is not None else m.get("sample_time", 0.1)
        result = preprocess(
            table.frame, op=op, path=path, sample_time=t, steady=steady, ma_e=ma_e,
            max_gap=max_gap, source=table.source, **kwargs,
        )
        if "truth" in m:  # a bench log: keep what the bench knows, for tests and reports
            for e in result.experiments.values():
                e["bench"] = {k: m[k] for k in ("engine", "seed", "truth") if k in m}
        results.append(result)
    if len({r.meta["sample_time"] for r in results}) > 1:
        raise click.ClickException("the logs have different sample times; give --sample-time")
    result = merge(results, sources=raw) if len(results) > 1 else results[0]
    for key, e in result.experiments.items():
        info(
            f"{key}: {e['source']} at {e['raw_rate']:g} Hz -> {result.meta['sample_time']:g} s;"
            f" steady {e['steady'][0]:g}..{e['steady'][1]:g} s: ne_e {e['ne_e']:.5g}, "
            f"tr_e {e['tr_e']:.5g}, fp_e {e['fp_e']:.5g}, lambda_e {e['lambda_e']:.5f}, "
            f"ma_e {e['ma_e']:.5g} ({e['ma_e_source']}), mf_e {e['mf_e']:.5g}; firing "
            f"{e['lowest_firing_frequency']:.3g} Hz attenuated {e['attenuation_at_firing_db']:.0f}"
            " dB"
        )
    info(f"{len(result.frame)} rows -> {display_name(output)}")
    write_table(result.frame, output, kind="signals", meta=result.meta)
