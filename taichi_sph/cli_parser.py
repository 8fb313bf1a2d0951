"""What every command line of the package shares: bad input is reported in one line on stderr, exit status 2.

cli.py and bench.py both import it (bench cannot import cli: cli dispatches to bench).
"""
from __future__ import annotations

import argparse
import json
import sys

EXIT_BAD_INPUT = 2  # a bad argument or case file: nothing was run


class Parser(argparse.ArgumentParser):
    """argparse with its usage dump replaced by one line, exit status EXIT_BAD_INPUT."""

    def error(self, message):
        print(f"error: {message} (see --help)", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)


def fail(message: str, status: int = EXIT_BAD_INPUT) -> int:
    """Report ``message`` in one line on stderr and return ``status``, for ``return fail(...)``."""
    print(f"error: {message}", file=sys.stderr)
    return status


def key_value(item: str) -> tuple[str, object]:
    """A command line's --set KEY=VALUE: the value as JSON (a number, a list, true, "text"), else as a number,
    else as text (so that numerics.pressure_gradient=renormalised needs no quotes)."""
    key, _, value = item.partition("=")
    try:
        return key, json.loads(value)
    except ValueError:
        pass
    try:
        return key, float(value)
    except ValueError:
        return key, value
