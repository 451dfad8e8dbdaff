"""Fixtures: the repository's files, the CLI's binary, and small archives it made."""

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def cli() -> Path:
    """The `cmws` binary the Makefile built (CMWS, or the test build's)."""
    return Path(os.environ.get("CMWS", ROOT / "target" / "debug" / "cmws"))


def run_cli(*args: str) -> None:
    subprocess.run([str(cli()), *args], check=True, capture_output=True, cwd=ROOT)


@pytest.fixture(scope="session")
def ncpa_archive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Twelve frames of the ideal loop scenario (no mirror), simulated by the CLI."""
    out = tmp_path_factory.mktemp("sim") / "ncpa"
    run_cli("simulate", "data/scenarios/ncpa-ideal.toml", "--frames", "12", "--out", str(out))
    return out


@pytest.fixture(scope="session")
def ncpa_reduction(ncpa_archive: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The CLI's reduction of that archive with the scenario's own pipeline."""
    out = tmp_path_factory.mktemp("red") / "reduced"
    run_cli(
        "reduce",
        "pipelines/ncpa-ideal.toml",
        "--input",
        str(ncpa_archive),
        "--out",
        str(out),
    )
    return out


@pytest.fixture(scope="session")
def scan_reduction(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The CLI's reduction of a small focus scan (three frames a position): its stacks,
    their co-add and the focus fit."""
    root = tmp_path_factory.mktemp("scan")
    run_cli("simulate", "data/scenarios/defocus-scan.toml", "--frames", "3", "--out", str(root / "scan"))
    out = root / "reduced"
    run_cli(
        "reduce",
        "pipelines/defocus-scan.toml",
        "--input",
        str(root / "scan"),
        "--out",
        str(out),
    )
    return out
