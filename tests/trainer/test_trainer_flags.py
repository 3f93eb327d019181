"""The trainer CLI takes a flag or subcommand only as written, with a did-you-mean."""

from __future__ import annotations

from pathlib import Path

import pytest

from trainer.__main__ import main


@pytest.mark.parametrize(
    ("argv", "hint"),
    [
        (["data", "--famil", "rgg", "--cache-dir", "{tmp}"], "did you mean --family?"),
        (["data", "--cache", "{tmp}"], "did you mean --cache-dir?"),
        (["trian"], "did you mean train?"),
    ],
)
def test_an_abbreviation_is_refused_with_a_hint(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, argv: list[str], hint: str
) -> None:
    # a tiny data set in tmp_path, should a flag be taken after all
    argv = [a.format(tmp=tmp_path) for a in argv] + (["--count", "2"] if argv[0] == "data" else [])
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and err.endswith(f"({hint})")
