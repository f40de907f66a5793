"""Fixtures of the Python package's tests: the batchsim command-line binary
(for comparisons with ``batchsim eval``) and a tiny trained run folder."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _binary() -> str:
    """``$BATCHSIM_BIN`` (CI sets it to the binary ``cargo test`` built), else
    the repository's release build, else one built now with
    ``cargo build --release --bin batchsim`` (results are the same bits
    under every build profile)."""
    given = os.environ.get("BATCHSIM_BIN")
    if given:
        if not Path(given).is_file():
            raise FileNotFoundError(f"BATCHSIM_BIN={given}: no such file")
        return given
    release = REPO / "target" / "release" / "batchsim"
    if not release.is_file():
        subprocess.run(
            ["cargo", "build", "--release", "--quiet", "--bin", "batchsim"],
            cwd=REPO,
            check=True,
        )
    return str(release)


@pytest.fixture(scope="session")
def batchsim_bin() -> str:
    return _binary()


def run_cli(binary: str, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run([binary, *args], capture_output=True, text=True, check=check, cwd=REPO)


def eval_json(binary: str, *args: str) -> dict:
    return json.loads(run_cli(binary, "eval", *args, "--json", "--quiet").stdout)


@pytest.fixture(scope="session")
def tiny_run(batchsim_bin, tmp_path_factory) -> Path:
    """A run folder trained for 2000 steps (seconds): config.toml and
    checkpoint.safetensors, no validation."""
    out = tmp_path_factory.mktemp("runs") / "tiny"
    run_cli(
        batchsim_bin,
        "train", "--steps", "2000", "--envs", "16", "--seed", "3", "--quiet",
        "--set", "sac.learning_starts=500", "--set", "run.validate_every=0",
        "--out", str(out),
    )  # fmt: skip
    assert (out / "checkpoint.safetensors").is_file(), sorted(p.name for p in out.iterdir())
    return out
