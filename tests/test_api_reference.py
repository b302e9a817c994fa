"""docs/api.md is generated from the docstrings by scripts/api_reference.py and must stay in step with them."""

from __future__ import annotations

import difflib
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import lt_graph

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "scripts" / "api_reference.py"
PAGE = ROOT / "docs" / "api.md"
REGENERATE = "run `python scripts/api_reference.py` (from the repository root) and commit docs/api.md"


@pytest.fixture(scope="module")
def generator():
    spec = importlib.util.spec_from_file_location("api_reference", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def rendered(generator):
    return generator.render()


def test_committed_page_equals_the_docstrings(rendered):
    assert PAGE.exists(), f"docs/api.md is missing: {REGENERATE}"
    committed = PAGE.read_text(encoding="utf-8")
    if committed != rendered:
        diff = "".join(list(difflib.unified_diff(committed.splitlines(True), rendered.splitlines(True),
                                                 "docs/api.md (committed)", "docs/api.md (from the docstrings)"))[:60])
        pytest.fail(f"docs/api.md is out of step with lt_graph.__all__ and the docstrings: {REGENERATE}\n{diff}")


def test_every_public_name_has_its_section(rendered):
    headings = re.findall(r"^## `lt\.(.+)`$", rendered, flags=re.M)
    assert headings == list(lt_graph.__all__)
    for name in ("smooth", "observability"):  # a function: its signature as code, its docstring
        assert f"lt.{name}(" in rendered
        assert getattr(lt_graph, name).__doc__.split("\n")[0].strip() in rendered
    assert "#### `lt.Result.covariance`" in rendered and "#### `lt.Replay.push`" in rendered
    assert "#### `lt.Log.select`" in rendered and "#### `lt.PathEstimate.sigma_m`" in rendered
    assert "`mirror_center_x_m`" in rendered  # the instruments' alignment parameters


def test_the_page_is_deterministic(rendered, generator):
    assert generator.render() == rendered
    assert not re.search(r"0x[0-9a-f]{6,}", rendered)  # no memory addresses
    assert not re.search(r"\b20\d\d-\d\d-\d\d\b", rendered)  # no dates


def test_check_mode_in_a_fresh_interpreter(tmp_path, rendered):
    """The command line writes the same page in another process (another hash seed), and --check sees it."""
    page = tmp_path / "api.md"
    env = dict(os.environ, PYTHONHASHSEED="12345")
    subprocess.run([sys.executable, str(SCRIPT), "--out", str(page)], check=True, env=env, capture_output=True)
    assert page.read_text(encoding="utf-8") == rendered
    check = subprocess.run([sys.executable, str(SCRIPT), "--out", str(page), "--check"], env=env,
                           capture_output=True, text=True)
    assert check.returncode == 0, check.stderr
    page.write_text(page.read_text(encoding="utf-8") + "stale\n", encoding="utf-8")
    stale = subprocess.run([sys.executable, str(SCRIPT), "--out", str(page), "--check"], env=env,
                           capture_output=True, text=True)
    assert stale.returncode == 1 and "python scripts/api_reference.py" in stale.stderr
