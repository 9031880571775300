"""``afrid model``: published models shipped with afrid."""

from __future__ import annotations

import click

from ._common import handle_errors, info, output_option, refuse_terminal_stdout


@click.group("model")
def group() -> None:
    """Models shipped with afrid.

    \b
    Example:
      afrid model paper -o paper.parquet
    """


@group.command("paper")
@output_option()
@click.option("--fuel-ops", default="OP1,OP4,OP9", show_default=True, metavar="OPS",
              help="Fuel-path models to include (comma list, or 'all').")
@click.option("--offsets", type=click.Choice(["local", "global"]), default="local",
              show_default=True, help="Eq. 10 offsets as published, or global offsets.")
@handle_errors
def paper(output: str, fuel_ops: str, offsets: str) -> None:
    """The published model of Tables II-IV as a network file.

    Air path: the 9 local models with Table IV's widths (sigma 260 1/min, 0.4 %, infinite
    outward at the edges); fuel path: OP1, OP4, OP9 with an infinite throttle width; delta 5.
    With several fuel models at one speed (--fuel-ops all) the fuel path uses the air path's
    throttle widths, since an infinite width could not tell them apart.

    \b
    Example:
      afrid model paper -o paper.parquet
      afrid model paper --fuel-ops all -o engine.parquet
    """
    refuse_terminal_stdout(output)
    from ..modelfiles import write_network
    from ..paper import ALL_OPS, published_network

    ops = ALL_OPS if fuel_ops.strip().lower() == "all" else tuple(
        s.strip().upper() for s in fuel_ops.split(",") if s.strip()
    )
    net = published_network(fuel_ops=ops, offsets=offsets)
    write_network(net, output, source="Poloni, Johansen, Rohal-Ilkiv, Tables II-IV")
    info(f"published model: air {len(net.air.models)} models, fuel {', '.join(net.fuel.ops)}"
         f" -> {output}")
