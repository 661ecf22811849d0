"""What the tests share about the command line."""

from __future__ import annotations

from fpctl.cli import main


def one_line_error(capsys, argv: list[str], *needles: str) -> str:
    """``fpctl ARGV`` exits 2 with one line on stderr that holds every needle; that line."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in err, err
    return err
