"""``python -m afrid``: the command line."""

from .cli import main

main()
