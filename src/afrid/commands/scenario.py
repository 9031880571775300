"""``afrid scenario``: the paper's synthetic input scenarios, simulated."""

from __future__ import annotations

import click

from ._common import handle_errors, info, output_option, refuse_terminal_stdout


@click.command("scenario")
@click.argument("name", type=click.Choice(["fig13", "fig14"]))
@click.option("--model", "model_path", default=None, metavar="NET",
              help="Network to simulate (default: the published model).")
@click.option("--no-simulate", is_flag=True, help="Write the inputs only.")
@click.option("--compare", "compare_path", default=None, metavar="NET|paper",
              help="Overlay the response of another network in the plot ('paper': the "
                   "published model).")
@click.option("--plot", "plot_path", default=None, metavar="FILE.png",
              help="Plot inputs and outputs (as Fig. 13 / 14).")
@output_option()
@handle_errors
def command(name: str, model_path: str | None, no_simulate: bool, compare_path: str | None,
            plot_path: str | None, output: str) -> None:
    """Write a scenario's inputs (time, ne, tr, fp) and the model's response.

    fig13: throttle steps 2-10 % while the speed moves between 1000 and 2000 1/min over
    200 s. fig14: pulse width steps 3.5-5 ms at 1500 1/min over 60 s.

    \b
    Example:
      afrid scenario fig13 --plot fig13.png -o fig13.parquet
      afrid scenario fig14 --no-simulate -o inputs.parquet
      afrid scenario fig13 --model net.parquet --compare paper --plot fig13.png -o f13.parquet
    """
    refuse_terminal_stdout(output)
    from ..files import Table, write_table
    from ..scenario import SCENARIOS, scenario
    from ..simulate import simulate_table

    net = _network(model_path)
    frame = scenario(name, net.sample_time)
    if not no_simulate:
        frame = simulate_table(net, Table(frame=frame, source=name))
    write_table(frame, output, kind="signals",
                meta={"scenario": name, "description": SCENARIOS[name],
                      "sample_time": net.sample_time, "model": model_path or "paper"})
    if plot_path:
        from ..plots import plot_scenario

        reference = None
        if compare_path is not None and not no_simulate:
            ref_net = _network(None if compare_path == "paper" else compare_path)
            reference = simulate_table(ref_net, Table(frame=scenario(name, net.sample_time),
                                                      source=name))
        plot_scenario(frame, plot_path, title=f"{name}: {SCENARIOS[name]}",
                      reference=reference,
                      labels=(_label(model_path), _label(compare_path)) if reference is not
                      None else ("", ""))
        info(f"wrote {plot_path}")
    info(f"scenario {name}: {len(frame)} samples -> {output}")


def _label(path: str | None) -> str:
    import os

    return "paper" if path in (None, "paper") else os.path.basename(path)


def _network(path: str | None):
    """The network at ``path``, or the published model for ``None``."""
    if path is None:
        from ..paper import published_network

        return published_network()
    from ..modelfiles import read_network

    return read_network(path)
