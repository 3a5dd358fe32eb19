"""Shared fixtures: the repository, the built `navbridge` binary (the CLI the
Python results are compared with) and a short-episode environment config."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def navbridge_bin() -> Path:
    """target/debug/navbridge (or $NAVBRIDGE_BIN); missing is a failure."""
    b = Path(os.environ.get("NAVBRIDGE_BIN", ROOT / "target" / "debug" / "navbridge"))
    if not b.is_absolute():
        b = ROOT / b
    assert b.is_file(), f"{b} is missing: build it with `cargo build` (scripts/test-all.sh does)"
    return b


@pytest.fixture(scope="session")
def cli_eval(navbridge_bin: Path, tmp_path_factory: pytest.TempPathFactory):
    """Runs `navbridge eval ... --json F` and returns the report (without
    the oracle's path efficiency unless `--efficiency` is among the args,
    as `navbridge.evaluate` defaults)."""

    def run(*args: str) -> dict:
        out = tmp_path_factory.mktemp("cli") / "report.json"
        if "--efficiency" in args:
            args = tuple(a for a in args if a != "--efficiency")
        else:
            args = (*args, "--no-efficiency")
        subprocess.run(
            [str(navbridge_bin), "eval", *args, "--json", str(out)],
            cwd=ROOT,
            check=True,
            capture_output=True,
            timeout=300,
        )
        return json.loads(out.read_text())

    return run


@pytest.fixture(scope="session")
def short_config(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Episodes of 12 s, so that time limits and autoresets come soon."""
    p = tmp_path_factory.mktemp("cfg") / "short.toml"
    p.write_text("max_time_s = 12.0\n")
    return p
