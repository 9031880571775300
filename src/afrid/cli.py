"""The ``afrid`` command line: a thin group that loads each subcommand only when it runs.

Loading lazily keeps ``afrid CMD --help`` fast: numpy, pandas, numba and matplotlib are
imported by the command that needs them, not by the group.
"""

from __future__ import annotations

import importlib

import click

from . import __version__

__all__ = ["main", "COMMANDS"]

#: subcommand name -> "module:attribute" of its click command
COMMANDS = {
    "design-prbs": "afrid.commands.design_prbs:command",
    "synth": "afrid.commands.synth:command",
    "preprocess": "afrid.commands.preprocess:command",
    "fit": "afrid.commands.fit:command",
    "assemble": "afrid.commands.assemble:command",
    "validate": "afrid.commands.validate:command",
    "simulate": "afrid.commands.simulate:command",
    "model": "afrid.commands.model:group",
    "inspect": "afrid.commands.inspect:command",
    "scenario": "afrid.commands.scenario:command",
    "import": "afrid.commands.import_log:command",
    "report": "afrid.commands.report:command",
}


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def __init__(self, *args, lazy: dict[str, str], **kwargs):
        super().__init__(*args, **kwargs)
        self.lazy = dict(lazy)

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(set(super().list_commands(ctx)) | set(self.lazy))

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in self.lazy:
            module, attr = self.lazy[cmd_name].split(":")
            try:
                return getattr(importlib.import_module(module), attr)
            except ModuleNotFoundError as exc:
                if exc.name != module:
                    raise
                return None  # a stage not built in this version
        return super().get_command(ctx, cmd_name)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        # the listing must not import every command: show names and one-line summaries
        rows = [(name, SUMMARIES.get(name, "")) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


SUMMARIES = {
    "design-prbs": "Design a maximum-length PRBS excitation for one operating point.",
    "synth": "Virtual test bench: a raw 1 kHz log from a network model as the engine.",
    "preprocess": "Filter, down-sample and convert a raw log to air / fuel masses.",
    "fit": "Fit a local ARX model with structure search by simulation SSR.",
    "assemble": "Build the network model file from local models.",
    "validate": "Simulate experiments with a network and compare with measured lambda.",
    "simulate": "Simulate a network on a signal table (ma_s, mf_s, lambda_s).",
    "model": "Published models (afrid model paper).",
    "inspect": "Tables and plots of a network's local models and weights.",
    "scenario": "The paper's synthetic input scenarios (Fig. 13 / 14).",
    "import": "Import MegaLogViewer / TunerStudio ECU logs as a signal table.",
    "report": "Write the campaign report (Markdown) from its results.",
}


@click.group(
    cls=LazyGroup,
    lazy=COMMANDS,
    context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100},
)
@click.version_option(__version__, prog_name="afrid")
def main() -> None:
    """afrid: identify air-fuel-ratio dynamics as a network of local ARX models.

    \b
    A campaign, stage by stage (every file is Parquet):
      afrid design-prbs --speed 1000 --signal tr --low 3.61 --high 4.21 -o exc.parquet
      afrid synth --model engine.parquet --op OP1 --path air --excitation exc.parquet -o raw.parquet
      afrid preprocess raw.parquet --op OP1 --path air -o OP1-air.parquet
      afrid fit OP1-air.parquet --op OP1 --path air -o OP1-air.model.parquet
      afrid assemble models/*.model.parquet -o net.parquet
      afrid validate --model net.parquet OP1-air.parquet --plot-dir plots/
    """
