"""STYLE.md: types on every public function, and a type checker run over common/ (and the
cores that are typed clean). This runs mypy for real; a type error fails the suite."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.support import REPO

CHECKED = ["common", "launch", "services"]


@pytest.mark.timeout(180)
def test_mypy_is_clean_on_common_and_the_cores():
    r = subprocess.run([sys.executable, "-m", "mypy", *CHECKED], cwd=REPO, capture_output=True,
                       text=True, timeout=170)
    assert r.returncode == 0, r.stdout + r.stderr
