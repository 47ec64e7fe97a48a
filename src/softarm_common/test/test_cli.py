"""The exit-code rule every command shares."""

from __future__ import annotations

import pytest

from softarm_common.cli import EXIT_ERROR, EXIT_INTERRUPTED, command_main
from softarm_common.errors import ConfigError


def test_errors_become_one_line_and_exit_codes(capsys: pytest.CaptureFixture[str]) -> None:
    @command_main("tool")
    def main(what: str) -> int:
        if what == "error":
            raise ConfigError("bad file x.yaml")
        if what == "interrupt":
            raise KeyboardInterrupt
        if what == "pipe":
            raise BrokenPipeError
        return 0

    assert main("ok") == 0
    assert main("error") == EXIT_ERROR == 2
    assert capsys.readouterr().err == "tool: error: bad file x.yaml\n"
    assert main("interrupt") == EXIT_INTERRUPTED == 130
    assert main("pipe") == 0
    assert capsys.readouterr().err == ""
    assert main.__name__ == "main"


def test_other_exceptions_are_bugs_and_keep_their_traceback() -> None:
    @command_main("tool")
    def main() -> int:
        raise RuntimeError("a bug")

    with pytest.raises(RuntimeError):
        main()
