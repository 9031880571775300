"""``afrid design-prbs``: a maximum-length PRBS excitation for one operating point."""

from __future__ import annotations

import click

from ._common import handle_errors, info, output_option, refuse_terminal_stdout

__all__ = ["command"]

_EXAMPLE = """
\b
Examples:
  afrid design-prbs --speed 1000 --signal tr --center 3.91 --amplitude 0.2 \\
      --clock-multiple 3 --order 10 --lead 10 -o OP1-air.exc.parquet
  afrid design-prbs --speed 1000 --signal fp --center 3.759 --lambda-band 0.92 1.08 \\
      --gain 0.0031 --steady-output 0.0103 --settle 200 --lead 10 --plot psd.png -o exc.parquet
"""


@click.command("design-prbs", epilog=_EXAMPLE)
@click.option("--speed", "ne", type=float, required=True, metavar="NE",
              help="Engine speed of the operating point [1/min].")
@click.option("--signal", type=click.Choice(["tr", "fp"]), required=True,
              help="Excited input: tr (air path) or fp (fuel path).")
@click.option("--cylinders", type=int, default=6, show_default=True)
@click.option("--banks", type=int, default=2, show_default=True,
              help="Exhaust banks; clock rule T_c > banks * T_seg.")
@click.option("--revs-per-cycle", type=int, default=2, show_default=True)
@click.option("--sample-time", type=float, default=0.1, show_default=True, metavar="T",
              help="Model sample time [s]; clock edges fall on its multiples.")
@click.option("--order", type=int, default=None, metavar="N", help="PRBS register length.")
@click.option("--settle", type=float, default=None, metavar="S",
              help="Instead of --order: the smallest order whose period covers S seconds.")
@click.option("--low", type=float, default=None, help="Low level.")
@click.option("--high", type=float, default=None, help="High level.")
@click.option("--center", type=float, default=None, help="Mid level (with --amplitude or "
              "--lambda-band).")
@click.option("--amplitude", type=float, default=None, help="Half the level difference.")
@click.option("--lambda-band", type=float, nargs=2, default=None, metavar="LO HI",
              help="Size the amplitude so the steady lambda stays in LO..HI (needs --gain, "
                   "--steady-output).")
@click.option("--gain", type=float, default=None,
              help="Local static gain (g/cyl per input unit) for --lambda-band.")
@click.option("--steady-output", type=float, default=None, metavar="M",
              help="Steady mass ma_e (air) or mf_e (fuel) [g/cyl] for --lambda-band.")
@click.option("--lambda-e", type=float, default=1.0, show_default=True,
              help="Steady lambda for --lambda-band.")
@click.option("--clock-multiple", "n_r", type=int, default=None, metavar="NR",
              help="n_r with T_c = NR * T; default the smallest the clock rule allows.")
@click.option("--rate", type=float, default=None, metavar="HZ",
              help="Rate of the written signal [Hz]. Default: 1 / sample time.")
@click.option("--periods", type=float, default=1.0, show_default=True)
@click.option("--lead", type=float, default=0.0, show_default=True, metavar="S",
              help="Seconds at the mid level first (the steady segment).")
@click.option("--seed", type=int, default=None,
              help="Initial register state, 1..2^N-1 (default all ones).")
@click.option("--plot", type=click.Path(dir_okay=False), default=None, metavar="FILE.png",
              help="Write the power spectral density (as the paper's Fig. 10).")
@click.option("--json", "as_json", is_flag=True, help="Print the design as JSON on stderr.")
@output_option()
@handle_errors
def command(ne, signal, cylinders, banks, revs_per_cycle, sample_time, order, settle, low,
            high, center, amplitude, lambda_band, gain, steady_output, lambda_e, n_r, rate,
            periods, lead, seed, plot, as_json, output):
    """Design a maximum-length PRBS between two levels for one operating point.

    The clock period T_c = NR * T is the smallest multiple of the model sample time longer
    than banks * T_seg (paper Eq. 24-26); a given --clock-multiple that breaks the rule is
    refused. The design goes to stderr, the excitation table (time and the signal) to -o.
    """
    if (order is None) == (settle is None):
        raise click.UsageError("give exactly one of --order and --settle")
    given = {"--low/--high": low is not None or high is not None,
             "--amplitude": amplitude is not None, "--lambda-band": lambda_band is not None}
    if sum(given.values()) != 1:
        raise click.UsageError(
            "give the levels one way: --low and --high, --center and --amplitude, or "
            "--center and --lambda-band"
        )
    if given["--low/--high"] and (low is None or high is None or center is not None):
        raise click.UsageError("--low and --high go together (without --center)")
    if (given["--amplitude"] or given["--lambda-band"]) and center is None:
        raise click.UsageError("--amplitude and --lambda-band need --center")
    if given["--lambda-band"] and (gain is None or steady_output is None):
        raise click.UsageError("--lambda-band needs --gain and --steady-output")
    refuse_terminal_stdout(output)

    import json

    from ..excitation import (
        design_prbs,
        excitation_frame,
        lambda_range,
        levels_from_lambda_band,
    )
    from ..files import display_name, write_table
    from ..paths import path_of_signal
    from ..timing import engine_timing

    if given["--low/--high"]:
        levels = (low, high)
    elif given["--amplitude"]:
        levels = (center - amplitude, center + amplitude)
    else:
        levels = levels_from_lambda_band(
            center=center, gain=gain, steady_output=steady_output,
            path=path_of_signal(signal),
            band=tuple(lambda_band), lambda_e=lambda_e,
        )
    timing = engine_timing(ne, cylinders=cylinders, revs_per_cycle=revs_per_cycle, banks=banks)
    design = design_prbs(
        timing=timing, signal=signal, sample_time=sample_time, order=order, settle=settle,
        levels=levels, n_r=n_r, lead=lead, periods=periods, rate=rate, seed=seed,
    )
    frame = excitation_frame(design)
    meta = design.to_meta()
    if gain is not None and steady_output is not None:
        meta["lambda_range"] = list(lambda_range(design, gain=gain, steady_output=steady_output,
                                                 lambda_e=lambda_e))
    if as_json:
        info(json.dumps(meta, indent=2))
    else:
        info(design.describe())
        if "lambda_range" in meta:
            lo, hi = meta["lambda_range"]
            info(f"steady lambda at the levels {lo:.4f} .. {hi:.4f}")
        info(f"{len(frame)} rows -> {display_name(output)}")
    write_table(frame, output, kind="excitation", meta=meta)
    if plot:
        from ..plots_excitation import plot_psd

        plot_psd([(f"{signal} PRBS", frame[signal].to_numpy(), design.rate)], plot)
        info(f"power spectral density -> {plot}")
