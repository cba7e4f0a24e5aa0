"""The README's Python example, run as written."""

import os
import re

import pytest

import handkin
from conftest import ROOT


def test_the_readme_example_runs(cli, tmp_path, monkeypatch, capsys):
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("## Python"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    assert len(code.strip().splitlines()) == 5
    # The example reads the demo's trial, as `cargo run --release -- demo` writes it.
    monkeypatch.chdir(tmp_path)
    r = cli("simulate", "--out", "demo", "--motion", "coupled", "--seed", handkin.DEFAULT_SEED)
    assert r.returncode == 0, r.stderr
    assert os.path.exists("demo/trial.trc")
    scope = {}
    with pytest.warns(handkin.HandkinWarning):
        exec(compile(code, "README.md", "exec"), scope)
    assert isinstance(scope["model"], handkin.Model)
    assert scope["angles"]["index_mcp.flexion"].shape == (1500,)
    assert "[" in capsys.readouterr().out
