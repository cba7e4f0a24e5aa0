"""Fixtures: the handkin command line, and trials it simulates.

The parity tests run the CLI on the same files as the module. The CLI is
$HANDKIN_CLI if set, else target/release/handkin of the repository (built
with `cargo build --release -p handkin-cli` if missing).
"""

import os
import pathlib
import subprocess
import warnings

import pytest

import handkin

ROOT = pathlib.Path(__file__).resolve().parents[3]


def _cli_path():
    given = os.environ.get("HANDKIN_CLI")
    if given:
        return pathlib.Path(given)
    path = ROOT / "target" / "release" / "handkin"
    if not path.exists():
        env = dict(os.environ)
        env.pop("CARGO_TARGET_DIR", None)
        subprocess.run(
            ["cargo", "build", "--release", "-p", "handkin-cli"],
            cwd=ROOT,
            env=env,
            check=True,
        )
    return path


@pytest.fixture(scope="session")
def cli():
    """Runs the CLI: cli(*args) -> CompletedProcess (text, not checked)."""
    path = _cli_path()

    def run(*args, cwd=None):
        return subprocess.run(
            [str(path), *map(str, args)],
            capture_output=True,
            text=True,
            cwd=cwd,
        )

    return run


@pytest.fixture(scope="session")
def demo_trial(cli, tmp_path_factory):
    """The demo's trial (coupled motion, the default seed: 1500 frames,
    42 markers), simulated by the CLI into a temporary folder."""
    out = tmp_path_factory.mktemp("demo")
    r = cli("simulate", "--out", out, "--motion", "coupled", "--seed", handkin.DEFAULT_SEED)
    assert r.returncode == 0, r.stderr
    return out / "trial.trc"


@pytest.fixture(scope="session")
def left_trial(cli, tmp_path_factory):
    """A left hand's trial (phased motion)."""
    out = tmp_path_factory.mktemp("left")
    r = cli("simulate", "--out", out, "--side", "left", "--seed", "7")
    assert r.returncode == 0, r.stderr
    return out / "trial.trc"


@pytest.fixture()
def quiet():
    """Silences handkin's warnings within a test."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", handkin.HandkinWarning)
        yield
