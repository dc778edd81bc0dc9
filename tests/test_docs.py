"""The documentation site builds with ``mkdocs build --strict``: a broken link, a missing page, an
unresolvable API identifier or a notebook that does not render fails the build."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_docs_build_strictly(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings")
    pytest.importorskip("mkdocs_jupyter")
    site = tmp_path / "site"
    run = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    api = (site / "api" / "studies" / "index.html").read_text()
    assert "ParametricSimulator" in api and "build_fmu" in api  # the API reference comes from the docstrings
    assert "--sampled" in (site / "commands" / "fmu" / "index.html").read_text()  # options from the parser
    assert (site / "notebooks" / "reproduction" / "index.html").is_file()
