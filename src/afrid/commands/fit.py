"""``afrid fit``: least-squares local ARX model with structure search by simulation SSR."""

from __future__ import annotations

import click

from ._common import (
    Number,
    check_outputs,
    examples,
    handle_errors,
    info,
    output_option,
    parse_range,
)

_EXAMPLES = examples(
    "afrid fit sample_data/estimation/OP1-air.parquet --op OP1 --path air -o OP1-air.parquet",
    "afrid fit sample_data/estimation/OP4-fuel.parquet \\",
    "    --val sample_data/validation/OP4-fuel.parquet --op OP4 --path fuel --ny 3 \\",
    "    --candidates OP4-fuel.candidates.parquet -o OP4-fuel.parquet",
    "afrid fit sample_data/estimation/OP1-fuel.parquet --op OP1 --path fuel --method oe \\",
    "    -o OP1-fuel.parquet",
)


def _span(text: str, option: str, minimum: int) -> tuple[int, int]:
    lo, hi = parse_range(text, option)
    if lo < minimum:
        raise click.ClickException(f"{option} must be >= {minimum}, got {text!r}")
    return lo, hi


@click.command("fit", epilog=_EXAMPLES)
@click.argument("data", nargs=-1, required=True, metavar="DATA...")
@click.option("--op", required=True, metavar="OP", help="Operating point label, e.g. OP1.")
@click.option("--path", "path", required=True, type=click.Choice(["air", "fuel"]),
              help="Subsystem: air (u = tr, y = ma) or fuel (u = fp, y = mf).")
@click.option("--ny", default="1:5", show_default=True, metavar="LO:HI",
              help="Output order range (inclusive); a single number fixes it.")
@click.option("--nu", default="1:4", show_default=True, metavar="LO:HI",
              help="Input order range (number of b coefficients after the delay).")
@click.option("--delay", default="0:8", show_default=True, metavar="LO:HI",
              help="Transport delay range d in samples.")
@click.option("--val-fraction", type=Number(0.0, min_open=True, maximum=1.0, max_open=True),
              default=None, metavar="F", show_default="0.3",
              help="Validate on the last F of each record, estimate on the rest.")
@click.option("--val", "val_path", default=None, metavar="FILE",
              help="Separate validation experiment (same --op / --path); all of DATA is then "
                   "estimation data.")
@click.option("--rel-tol", type=Number(0.0), default=None, metavar="T", show_default="0.02",
              help="Parsimony margin: the fewest-parameter stable candidate whose simulation "
                   "SSR is within (1 + T) of the best is chosen.")
@click.option("--method", type=click.Choice(["arx", "oe"]), default="arx", show_default=True,
              help="arx: least squares; oe: refine the best candidates on the free-run error "
                   "(output error, for noise on the measured lambda; docs/identification.md).")
@click.option("--fixed-range", is_flag=True,
              help="Only warn when the chosen structure is on the edge of --ny / --nu / "
                   "--delay; by default that range is widened once and searched again.")
@click.option("--no-prefilter", is_flag=True,
              help="Fit the held command as it is, not through the anti-alias filter the "
                   "measured output went through (the method before issue 11).")
@click.option("--candidates", "candidates_path", default=None, metavar="FILE",
              help="Write every candidate's figures (kind 'candidates') to FILE.")
@output_option(help_text="Local-model Parquet file ('-': stdout, refused on a terminal).")
@handle_errors
def command(
    data: tuple[str, ...], op: str, path: str, ny: str, nu: str, delay: str,
    val_fraction: float | None, val_path: str | None, rel_tol: float | None, method: str,
    fixed_range: bool, no_prefilter: bool, candidates_path: str | None, output: str,
) -> None:
    """Fit the local ARX model of one path at one operating point from preprocessed DATA.

    Every structure (ny, nu, d) in the ranges is estimated by least squares on deviation
    variables and simulated free-run on the validation data; the structure is chosen by the
    free-run SSR (paper Eq. 21-22) with a parsimony margin (--rel-tol), never an unstable
    one. A choice on the edge of a range widens that range once (warning on stderr; the
    candidates table marks the new rows), unless --fixed-range. The command is seen through
    the same anti-alias filter as the measured output (--no-prefilter: not). The offset c
    follows from the steady state (Eq. 10). See docs/identification.md.
    """
    if val_path is not None and val_fraction is not None:
        raise click.UsageError("give either --val FILE or --val-fraction F, not both")
    ranges = {
        "ny": _span(ny, "--ny", 1), "nu": _span(nu, "--nu", 1), "d": _span(delay, "--delay", 0),
    }
    check_outputs({"-o": output, "--candidates": candidates_path}, inputs=(*data, val_path))

    from ..arx import DEFAULT_REL_TOL
    from ..files import display_name, read_table, write_table
    from ..fit import experiment_from_table, fit_local_model
    from ..modelfiles import write_local_models

    experiments = [experiment_from_table(read_table(p, kind="signals", min_rows=1), op=op,
                                         path=path) for p in data]
    val = None
    if val_path is not None:
        val = [experiment_from_table(read_table(val_path, kind="signals", min_rows=1), op=op,
                                     path=path)]
    fraction = 0.3 if val_fraction is None else val_fraction

    tol = DEFAULT_REL_TOL if rel_tol is None else rel_tol
    result = fit_local_model(experiments, val=val, val_fraction=fraction, rel_tol=tol,
                             method=method, widen=not fixed_range, prefilter=not no_prefilter,
                             **ranges)
    m = result.model
    searched = result.search.ranges.as_dict()
    search = {
        "ny": searched["ny"], "nu": searched["nu"], "d": searched["d"],
        "requested": {k: list(v) for k, v in ranges.items()},
        "widened": result.search.widened, "edges": dict(result.search.edges),
        "rel_tol": tol, "val_fraction": None if val is not None else fraction,
        "method": method, "prefilter": not no_prefilter,
    }
    meta = {
        "sample_time": m.sample_time, "sources": list(data), "validation": val_path,
        "search": search,
    }
    if candidates_path is not None:
        write_table(result.candidates, candidates_path, kind="candidates",
                    meta={**meta, "op": op, "path": path})
    write_local_models([m], output, **meta)

    q = m.quality
    n_cand = len(result.candidates)
    n_unstable = int((~result.candidates["stable"]).sum())
    info(
        f"{op}/{path}: chose ny={m.ny}, nu={m.nu}, d={m.d} of {n_cand} candidates "
        f"({n_unstable} unstable); ssr_sim={q['ssr_sim']:.6g}, fit={q['fit_percent']:.1f} %, "
        f"n_est={q['n_est']}, n_val={q['n_val']}, max pole {m.max_pole_modulus:.3f}, "
        f"cond {q['cond']:.3g}"
    )
    info(f"  residuals (validation, 99 %): whiteness {_verdict(q['resid_white'])}, "
         f"input cross-correlation {_verdict(q['resid_independent'])}")
    info(f"  a = [{', '.join(f'{x:.5g}' for x in m.a)}]")
    info(f"  b = [{', '.join(f'{x:.5g}' for x in m.b)}]   c = {m.c:.6g}")
    info(f"-> {display_name(output, output=True)}"
         + (f" (candidates: {display_name(candidates_path, output=True)})"
            if candidates_path else ""))


def _verdict(passed: bool) -> str:
    return "pass" if passed else "FAIL"
