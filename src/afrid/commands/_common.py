"""Shared pieces of the subcommands: error handling, warnings and progress on stderr.

Only click is imported here, so every command's ``--help`` stays fast.
"""

from __future__ import annotations

import functools
import sys
import warnings
from collections.abc import Callable
from typing import Any, TypeVar

import click

__all__ = ["handle_errors", "output_option", "info", "refuse_terminal_stdout", "parse_range"]

F = TypeVar("F", bound=Callable[..., Any])


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    click.echo(f"warning: {message}", err=True)


def handle_errors(func: F) -> F:
    """Turn afrid's errors into a click error (exit status 1, no traceback).

    Warnings raised by the library are shown on stderr as ``warning: ...``.
    """

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        from ..errors import AfridError

        with warnings.catch_warnings():
            warnings.simplefilter("always")
            warnings.showwarning = _show_warning
            try:
                return func(*args, **kwargs)
            except AfridError as exc:
                raise click.ClickException(str(exc)) from None
            except MemoryError:
                raise click.ClickException(
                    "out of memory; process the data in smaller files"
                ) from None

    return wrapper  # type: ignore[return-value]


def output_option(default: str | None = "-", help_text: str | None = None) -> Callable[[F], F]:
    """The ``-o / --output`` option (``-`` for stdout)."""
    return click.option(
        "-o", "--output", default=default, show_default=default is not None,
        metavar="FILE", help=help_text or "Output Parquet file ('-' for stdout).",
    )


def info(message: str) -> None:
    """A line for the user on stderr (never stdout: stdout carries data)."""
    click.echo(message, err=True)


def refuse_terminal_stdout(output: str) -> None:
    """Refuse to write binary Parquet to a terminal."""
    if output == "-" and sys.stdout.isatty():
        raise click.UsageError("refusing to write Parquet to a terminal; give -o FILE or pipe it")


def parse_range(text: str, option: str) -> tuple[int, int]:
    """``"1:5"`` -> (1, 5) inclusive; ``"3"`` -> (3, 3)."""
    try:
        if ":" in text:
            lo, hi = text.split(":", 1)
            out = (int(lo), int(hi))
        else:
            out = (int(text), int(text))
    except ValueError:
        raise click.BadParameter(
            f"must be N or LO:HI with whole numbers, got {text!r}", param_hint=option
        ) from None
    # well-formed but unusable ranges are data errors of the search (exit 1, as other
    # identification errors), malformed text is bad usage (exit 2)
    if out[0] > out[1]:
        raise click.ClickException(f"{option} {text!r} is an empty range (LO > HI); give LO:HI")
    if out[0] < 0:
        raise click.ClickException(f"{option} must be >= 0, got {text!r}")
    return out
