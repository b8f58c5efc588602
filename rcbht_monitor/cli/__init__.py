"""``rcbht``: encode, plot, train, predict, evaluate, replay and convert trials. The parser
is in :mod:`.parser`, the commands in one module per family beside it."""

from __future__ import annotations

import os
import sys

from rcbht_monitor.cli.common import _config, _load, _warn
from rcbht_monitor.cli.parser import build_parser

__all__ = ["_config", "_load", "build_parser", "main"]


def main(argv: list[str] | None = None) -> int:
    """Run one ``rcbht`` command.

    Args:
        argv: the command line after ``rcbht`` (None: ``sys.argv[1:]``).

    Returns:
        The exit code: 0, or 2 for an input error (printed as ``rcbht CMD: error: ...``).
    """
    args = build_parser().parse_args(argv)
    _warn.verbose = args.verbose
    try:
        return args.func(args)
    except BrokenPipeError:  # e.g. `rcbht predict ... | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (FileNotFoundError, ValueError, OSError) as exc:
        print(f"rcbht {args.command}: error: {exc}", file=sys.stderr)
        return 2
    finally:
        _warn.flush()
