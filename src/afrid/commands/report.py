"""``afrid report``: the campaign report in Markdown."""

from __future__ import annotations

import click

from ._common import handle_errors, info


@click.command("report")
@click.argument("model_paths", metavar="LOCAL...", nargs=-1, required=True)
@click.option("--metrics", "metrics_path", required=True, metavar="FILE",
              help="Validation metrics with global offsets (afrid validate -o).")
@click.option("--metrics-local", "metrics_local_path", required=True, metavar="FILE",
              help="Validation metrics with local (Eq. 10) offsets.")
@click.option("--engine", "engine_path", default=None, metavar="NET",
              help="The true engine for gain checks [default: the bench's engine].")
@click.option("--no-engine", is_flag=True, help="Real data: no true engine to compare with.")
@click.option("--figure", "figures", multiple=True, metavar="PNG",
              help="A figure to include (path relative to the report; repeatable).")
@click.option("--note", "notes", multiple=True, help="A paragraph for the top (repeatable).")
@click.option("-o", "--output", required=True, metavar="FILE.md", help="The report file.")
@handle_errors
def command(model_paths, metrics_path, metrics_local_path, engine_path, no_engine, figures,
            notes, output) -> None:
    """Write the campaign report: local models against the true and published ones, global
    validation with both offset modes, and the figures.

    \b
    Example:
      afrid report out/models/*.parquet --metrics out/metrics-global.parquet \\
          --metrics-local out/metrics-local.parquet --figure plots/validation-air.png \\
          -o out/report.md
    """
    import os
    import tempfile

    from ..files import read_table
    from ..modelfiles import read_local_models, read_network
    from ..paper import published_models
    from ..report import campaign_report
    from ..validate import model_comparison

    models = [m for p in model_paths for m in read_local_models(p)]
    models.sort(key=lambda m: (m.path, int(m.op[2:]) if m.op[2:].isdigit() else 0, m.op))
    if no_engine:
        engine = None
    elif engine_path:
        engine = read_network(engine_path)
    else:
        from ..paper import bench_engine

        engine = bench_engine()
    published = published_models()
    text = campaign_report(
        models=models, published=published,
        comparison=model_comparison(models, engine, published),
        metrics_global=read_table(metrics_path, kind="metrics").frame,
        metrics_local=read_table(metrics_local_path, kind="metrics").frame,
        figures=figures, notes=notes,
    )
    folder = os.path.dirname(os.path.abspath(output))
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".report.", suffix=".md")
    with os.fdopen(fd, "w") as fh:
        fh.write(text + "\n")
    os.replace(tmp, output)
    info(f"report -> {output}")
