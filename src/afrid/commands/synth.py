"""``afrid synth``: the virtual engine test bench (a raw 1 kHz log from a network model)."""

from __future__ import annotations

import click

from ._common import (
    Number,
    check_outputs,
    examples,
    handle_errors,
    info,
    max_samples_option,
    model_option,
    output_option,
)

__all__ = ["command"]

_EXAMPLE = examples(
    "afrid design-prbs --speed 1000 --signal tr --center 3.91 --amplitude 0.2 --order 8 \\",
    "    --lead 10 -o OP1-air.exc.parquet",
    "afrid synth --op OP1 --excitation OP1-air.exc.parquet --seed 1 -o OP1-air.raw.parquet",
    "afrid model paper -o paper.parquet",
    "afrid design-prbs --speed 1500 --signal fp --center 3.7431 --amplitude 0.25 --order 8 \\",
    "    -o OP4-fuel.exc.parquet",
    "afrid synth --model paper.parquet --op OP4 --path fuel --excitation OP4-fuel.exc.parquet \\",
    "    --noise-lambda 0.005 -o OP4-fuel.raw.parquet",
)


@click.command("synth", epilog=_EXAMPLE)
@model_option("Network file run as the true engine.",
              show_default="the published model with all nine fuel-path models (docs/bench.md)")
@click.option("--op", required=True, help="Operating point of the model (e.g. OP1).")
@click.option("--path", type=click.Choice(["air", "fuel"]), default=None,
              show_default="from the excitation's column (tr: air, fp: fuel)",
              help="Path excited.")
@click.option("--excitation", required=True, metavar="EXC",
              help="Excitation file (time and tr or fp), e.g. from afrid design-prbs.")
@click.option("--rate", type=Number(0.0, min_open=True), default=1000.0, show_default=True,
              metavar="HZ",
              help="Log rate, a whole multiple of the model rate.")
@click.option("--hold", type=Number(), default=None, show_default="the op's steady value",
              help="Value of the input not excited.")
@click.option("--noise-lambda", type=Number(0.0), default=0.003, show_default=True,
              help="EGO sensor noise, standard deviation at the log rate.")
@click.option("--noise-maf", type=Number(0.0), default=0.01, show_default=True,
              help="Air-flow meter noise, relative standard deviation.")
@click.option("--noise-ne", type=Number(0.0), default=2.0, show_default=True,
              help="Speed noise, standard deviation [1/min].")
@click.option("--ripple-lambda", type=Number(0.0), default=0.01, show_default=True,
              help="Lambda ripple at the firing frequency, relative amplitude.")
@click.option("--ripple-bank", type=Number(0.0), default=0.005, show_default=True,
              help="Lambda ripple at one bank's firing frequency, relative amplitude.")
@click.option("--pulsation-maf", type=Number(0.0), default=0.03, show_default=True,
              help="maf pulsation at the firing frequency, relative amplitude.")
@click.option("--cylinders", type=click.IntRange(min=1), default=None,
              show_default="the excitation's metadata, else 6")
@click.option("--banks", type=click.IntRange(min=1), default=None,
              show_default="the excitation's metadata, else 2")
@click.option("--revs-per-cycle", type=click.IntRange(min=1), default=None,
              show_default="the excitation's metadata, else 2")
@click.option("--seed", type=int, default=0, show_default=True, help="Noise seed.")
@max_samples_option()
@output_option()
@handle_errors
def command(model_path, op, path, excitation, rate, hold, noise_lambda, noise_maf, noise_ne,
            ripple_lambda, ripple_bank, pulsation_maf, cylinders, banks, revs_per_cycle, seed,
            max_samples, output):
    """Virtual engine test bench: run a network model as the true engine at one operating point.

    Constant speed, the excited input from EXC (held between its samples), the other input
    held at its steady value; writes a raw log time, ne, tr, fp, lambda, maf at --rate with
    EGO noise, crank-synchronous ripple, maf pulsation and speed noise. Reproducible by seed.
    """
    check_outputs({"-o": output}, inputs=(model_path, excitation))
    from ..bench import BenchConfig, run_bench
    from ..files import display_name, read_table, write_table

    exc = read_table(excitation, kind=("excitation", "signals"), min_rows=1)
    em = dict(exc.meta)
    geometry = {
        "cylinders": cylinders if cylinders is not None else em.get("cylinders", 6),
        "banks": banks if banks is not None else em.get("banks", 2),
        "revs_per_cycle": (revs_per_cycle if revs_per_cycle is not None
                           else em.get("revs_per_cycle", 2)),
    }
    config = BenchConfig(
        rate=rate, noise_lambda=noise_lambda, noise_maf=noise_maf, noise_ne=noise_ne,
        ripple_lambda=ripple_lambda, ripple_bank=ripple_bank, pulsation_maf=pulsation_maf,
        seed=seed, **geometry,
    )
    if model_path is None:
        from ..paper import BENCH_ENGINE, bench_engine

        network, name = bench_engine(), BENCH_ENGINE
    else:
        from ..modelfiles import read_network

        network, name = read_network(model_path), display_name(model_path)
    run = run_bench(
        exc.frame, op=op, network=network, path=path, config=config, hold=hold,
        engine_name=name, excitation_meta=em, source=exc.source, max_samples=max_samples,
    )
    p = run.point
    lam = run.truth["lambda"]
    info(
        f"{run.meta['engine']} at {op} ({run.meta['path']} path): ne {p.ne_e:g} 1/min, "
        f"tr {p.tr_e:.4g} %, fp {p.fp_e:.4g} ms; steady ma {p.ma_e:.5g} g/cyl, "
        f"mf {p.mf_e:.5g} g/cyl, lambda {p.lambda_e:.4f}; true lambda {lam.min():.4f} .. "
        f"{lam.max():.4f}"
    )
    info(f"{len(run.frame)} rows at {config.rate:g} Hz -> {display_name(output, output=True)}")
    write_table(run.frame, output, kind="signals", meta=run.meta)
