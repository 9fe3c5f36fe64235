"""Shared fixtures: the path to ../shared/data (real recordings) and a CLI runner."""

from __future__ import annotations

import io
import subprocess
import sys
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest

import headrig  # noqa: F401  (imported before any numpy: it pins BLAS to one thread)

REPO = Path(__file__).resolve().parent.parent

from shared_paths import SHARED_DATA  # noqa: E402

TEST_DATA = REPO / "tests" / "data"


@pytest.fixture
def shared_data() -> Path:
    """../shared/data, where the team's real recordings live; tests using it skip when it is absent
    (a user's fresh clone has no ../shared). Set HEADRIG_SHARED_DATA to point elsewhere."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real recordings not available: {SHARED_DATA} does not exist (set HEADRIG_SHARED_DATA)")
    return SHARED_DATA


@pytest.fixture
def test_data() -> Path:
    return TEST_DATA


class CliResult:
    def __init__(self, code: int, out: str, err: str) -> None:
        self.code, self.out, self.err = code, out, err

    def __repr__(self) -> str:
        return f"CliResult(code={self.code}, out={self.out[-500:]!r}, err={self.err[-500:]!r})"


def run_cli(*args: str) -> CliResult:
    """Run ``headrig ARGS`` in-process and capture its exit code and output."""
    from headrig.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:  # argparse usage errors
            code = int(exc.code or 0)
    return CliResult(code, out.getvalue(), err.getvalue())


def run_cli_subprocess(*args: str, timeout: float = 120, **kwargs) -> subprocess.CompletedProcess:  # type: ignore[no-untyped-def]
    """Run the installed ``headrig`` entry point as a separate process (as a user's shell would)."""
    return subprocess.run([sys.executable, "-m", "headrig.cli.main", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, **kwargs)


@pytest.fixture
def cli():
    return run_cli
