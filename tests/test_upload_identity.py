"""The CI-sized version of bench/upload_identity.py: over a lossy line, no table other than the intended
one is ever armed, and no upload is reported done while the device holds another table."""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

import pytest

_BENCH = Path(__file__).resolve().parents[1] / "bench" / "upload_identity.py"
_spec = importlib.util.spec_from_file_location("upload_identity", _BENCH)
upload_identity = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(upload_identity)

TARGETS = ["sim"] + (["native"] if shutil.which("cc") or shutil.which("gcc") else [])


@pytest.mark.slow
@pytest.mark.parametrize("target", TARGETS)
@pytest.mark.parametrize(("p", "uploads"), [(0.01, 40), (0.001, 120)])
def test_no_wrong_table_is_armed_over_a_lossy_line(target, p, uploads):
    c = upload_identity.campaign(target, uploads, p, seed={"sim": 3, "native": 4}[target] + uploads)
    assert c["uploads"] == uploads and c["armed"] > 0 and c["reported_ok"] > 0
    assert c["wrong_armed"] == 0, c
    assert c["ok_but_other_table"] == 0, c
