"""``afrid inspect``: the local models of a network, as a table and plots."""

from __future__ import annotations

import click

from ._common import handle_errors, info


@click.command("inspect")
@click.argument("network_path", metavar="NET")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout.")
@click.option("--plot", "plot_dir", metavar="DIR", default=None,
              help="Write step responses and weighting functions per path into DIR.")
@handle_errors
def command(network_path: str, as_json: bool, plot_dir: str | None) -> None:
    """Per local model: path, op, ny, nu, d, static gain, poles, largest pole modulus,
    dominant time constant [s] and stability.

    \b
    Example:
      afrid model paper -o paper.parquet
      afrid inspect paper.parquet --plot figs/
      afrid inspect paper.parquet --json | jq '.models[] | .static_gain'
    """
    import json
    import os

    from ..inspect import format_summary, local_model_summary, summary_records
    from ..modelfiles import read_network

    net = read_network(network_path)
    summary = local_model_summary(net)
    info(format_summary(summary))
    if as_json:
        doc = {"file": network_path, "sample_time": net.sample_time, "delta": net.delta,
               "lth": net.lth, "models": summary_records(summary)}
        click.echo(json.dumps(doc, indent=2))
    if plot_dir:
        from ..plots import network_figures

        os.makedirs(plot_dir, exist_ok=True)
        for f in network_figures(net, plot_dir):
            info(f"wrote {f}")
