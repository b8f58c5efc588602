"""The ``rcbht`` command line: defaults and help, options, error messages, evaluate --model."""

from __future__ import annotations

import pytest

from rcbht_monitor import cli


def _help(capsys, *argv: str) -> str:
    """The help text of ``rcbht ARGV --help``, whitespace collapsed."""
    with pytest.raises(SystemExit) as exc:
        cli.main([*argv, "--help"])
    assert exc.value.code == 0
    return " ".join(capsys.readouterr().out.split())


@pytest.mark.parametrize("command", ["encode", "plot", "bench", "train", "evaluate"])
def test_profile_default_is_online_and_help_says_so(capsys, command):
    assert "(default: online)" in _help(capsys, command)


def test_encode_and_plot_default_to_online():
    parser = cli.build_parser()
    assert parser.parse_args(["encode", "T", "--out", "O"]).profile == "online"
    assert parser.parse_args(["plot", "T", "-o", "x.png"]).profile == "online"
