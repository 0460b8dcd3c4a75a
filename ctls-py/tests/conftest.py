"""Shared fixtures: the command-line tool the package is compared with."""

import json
import os
import pathlib
import re
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def cli():
    """Runs ``ctls-radar`` (``$CTLS_RADAR_CLI``, else the workspace's
    release build): ``cli(args, stdin) -> (exit code, stdout, stderr)``."""
    path = pathlib.Path(os.environ.get("CTLS_RADAR_CLI", ROOT / "target" / "release" / "ctls-radar"))
    if not path.exists():
        pytest.fail(f"{path} is missing: build it with `cargo build --release -p ctls-radar`")

    def run(args, stdin=""):
        p = subprocess.run([str(path), *args], input=stdin, capture_output=True, text=True)
        return p.returncode, p.stdout, p.stderr

    return run


_LOCATION = re.compile(r" at line \d+ column \d+$")


def without_location(message: str) -> str:
    """A parse error's message without its position in the text (a dict
    has no lines; its JSON text differs from json.dumps' in spacing)."""
    return _LOCATION.sub("", message.strip())


def dumps(case) -> str:
    return json.dumps(case)
