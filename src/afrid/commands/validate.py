"""``afrid validate``: simulated against measured lambda, per experiment."""

from __future__ import annotations

import click

from ._common import handle_errors, info


@click.command("validate")
@click.option("--model", "model_path", required=True, metavar="NET", help="Network model file.")
@click.argument("data_paths", metavar="DATA...", nargs=-1, required=True)
@click.option("-o", "--output", default=None, metavar="METRICS",
              help="Write the metrics table as Parquet ('-' for stdout).")
@click.option("--plot-dir", default=None, metavar="DIR",
              help="Plots of measured and simulated lambda per path (Fig. 11 / 12).")
@click.option("--json", "as_json", is_flag=True, help="Print the metrics as JSON on stdout.")
@click.option("--series", default=None, metavar="FILE",
              help="Also write the measured and simulated series of every experiment.")
@handle_errors
def command(model_path, data_paths, output, plot_dir, as_json, series) -> None:
    """Simulate each experiment with its measured inputs (the other path at its steady
    mass) and compare with the measured lambda: n, rmse, fit_percent, max_abs_error, bias.

    \b
    Example:
      afrid validate --model net.parquet sample_data/validation/*.parquet \\
          -o metrics.parquet --plot-dir plots/
    """
    if output == "-" and as_json:
        raise click.UsageError("--json and -o - both write to stdout; choose one")
    import json
    import os

    import pandas as pd

    from ..files import read_table, write_table
    from ..modelfiles import read_network
    from ..validate import format_metrics, metrics_frame, validate_table

    net = read_network(model_path)
    results = []
    for path in data_paths:
        results.extend(validate_table(net, read_table(path, kind="signals")))
    frame = metrics_frame(results)
    info(format_metrics(frame))
    if plot_dir:
        from ..plots import plot_validation

        os.makedirs(plot_dir, exist_ok=True)
        for p in ("air", "fuel"):
            part = [(r.key, r.frame, r.metrics) for r in results if r.path == p]
            if part:
                target = os.path.join(plot_dir, f"validation-{p}.png")
                plot_validation(part, target, title=f"{p} path: measured and simulated lambda")
                info(f"wrote {target}")
    meta = {"model": model_path, "data": list(data_paths)}
    if series:
        frames = [r.frame.assign(op=r.op, path=r.path) for r in results]
        write_table(pd.concat(frames, ignore_index=True), series, kind="signals", meta=meta)
    if output:
        write_table(frame, output, kind="metrics", meta=meta)
    if as_json:
        click.echo(json.dumps({"model": model_path, "experiments": frame.to_dict("records")},
                              indent=2))
