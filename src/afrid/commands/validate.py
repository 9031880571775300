"""``afrid validate``: simulated against measured lambda, per experiment."""

from __future__ import annotations

import click

from ._common import (
    check_outputs,
    echo_json,
    examples,
    handle_errors,
    info,
    json_option,
    model_option,
    output_option,
    plot_option,
    plot_target,
)

_EXAMPLES = examples(
    "afrid validate --model out/network.parquet sample_data/validation/*.parquet \\",
    "    --plot plots -o metrics.parquet",
    "afrid validate --model out/network-local.parquet sample_data/validation/OP1-air.parquet \\",
    "    --series series.parquet --json -o metrics-local.parquet",
)


@click.command("validate", epilog=_EXAMPLES)
@model_option("Network model file.", required=True)
@click.argument("data_paths", metavar="DATA...", nargs=-1, required=True)
@output_option("The metrics table, Parquet ('-': stdout, refused on a terminal).")
@plot_option("validation-air.png, validation-fuel.png, measured and simulated lambda per "
             "experiment (Fig. 11 / 12)")
@json_option("the metrics")
@click.option("--series", default=None, metavar="FILE",
              help="Also write the measured and simulated series of every experiment.")
@handle_errors
def command(model_path, data_paths, output, plot_dir, as_json, series) -> None:
    """Simulate each experiment with its measured inputs (the other path at its steady
    mass) and compare with the measured lambda: n, rmse, fit_percent, max_abs_error, bias.
    The table goes to stderr, the metrics to -o.
    """
    check_outputs({"-o": output, "--series": series, "--json": "-" if as_json else None},
                  inputs=(model_path, *data_paths), plot_dir=plot_dir)
    import pandas as pd

    from ..files import read_table, write_table
    from ..modelfiles import read_network
    from ..validate import format_metrics, metrics_frame, validate_table

    net = read_network(model_path)
    results = []
    for path in data_paths:
        results.extend(validate_table(net, read_table(path, kind="signals", min_rows=1)))
    frame = metrics_frame(results)
    info(format_metrics(frame))
    meta = {"model": model_path, "data": list(data_paths)}
    write_table(frame, output, kind="metrics", meta=meta)
    if series:
        frames = [r.frame.assign(op=r.op, path=r.path) for r in results]
        write_table(pd.concat(frames, ignore_index=True), series, kind="signals", meta=meta)
    if as_json:
        echo_json({"model": model_path, "experiments": frame.to_dict("records")})
    if plot_dir is not None:
        from ..plots import plot_validation, save_figure

        for p in ("air", "fuel"):
            part = [(r.key, r.frame, r.metrics) for r in results if r.path == p]
            if part:
                target = plot_target(plot_dir, f"validation-{p}.png")
                save_figure(plot_validation(part, f"{p} path: measured and simulated lambda"),
                            target)
                info(f"wrote {target}")
