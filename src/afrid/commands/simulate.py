"""``afrid simulate``: run a network model on a signal table."""

from __future__ import annotations

import click

from ._common import handle_errors, info, output_option, refuse_terminal_stdout


@click.command("simulate")
@click.option("--model", "model_path", required=True, metavar="NET",
              help="Network model file (afrid assemble / afrid model paper).")
@click.argument("input_path", metavar="INPUT")
@output_option()
@handle_errors
def command(model_path: str, input_path: str, output: str) -> None:
    """Simulate the network on INPUT (columns time, ne, tr, fp) and add ma_s, mf_s, lambda_s.

    The time step of INPUT must be the model's sample time. Stacked experiments (op, path
    columns) are simulated one by one, each from its own steady state.

    \b
    Example:
      afrid model paper -o paper.parquet
      afrid scenario fig13 -o fig13.parquet
      afrid simulate --model paper.parquet fig13.parquet -o fig13-sim.parquet
    """
    refuse_terminal_stdout(output)
    from ..files import read_table, write_table
    from ..modelfiles import read_network
    from ..simulate import simulate_table

    network = read_network(model_path)
    table = read_table(input_path, kind=("signals",), arrow=True)
    data = simulate_table(network, table)
    write_table(data, output, kind="signals", meta={**dict(table.meta),
                                                     "simulated_with": model_path})
    info(f"simulated {data.num_rows} samples with {model_path} -> {output}")
