"""A bounded fuzzing run of the firmware core in CI (bench/fuzz_core.py runs it longer): libFuzzer with ASan
and UBSan over the frame decoder and the state machine, with a checker that sees every output write."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import pytest

_BENCH = Path(__file__).resolve().parents[1] / "bench" / "fuzz_core.py"
_spec = importlib.util.spec_from_file_location("fuzz_core", _BENCH)
fuzz_core = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fuzz_core)

SECONDS = int(os.environ.get("HOST_ILC_FUZZ_SECONDS", "60"))


@pytest.mark.slow
def test_the_core_survives_a_bounded_fuzzing_run(tmp_path):
    if fuzz_core.clang() is None:
        if os.environ.get("CI"):
            pytest.fail("CI must install clang and libclang-rt-14-dev for the fuzzing run (.ci/run)")
        pytest.skip("needs clang with libFuzzer (apt-get install clang libclang-rt-14-dev)")
    rc, stats = fuzz_core.run(SECONDS, fuzz_core.ROOT / "examples" / "robot.toml", tmp_path / "artifacts")
    assert rc == 0, f"the checker or a sanitizer found a bug; input in {tmp_path / 'artifacts'}:\n{stats['log_tail']}"
    assert int(stats["number_of_executed_units"]) > 1000  # it ran, from the seeds


def test_the_seeds_are_the_ones_the_script_makes():
    """The corpus in the repo is what tests/fuzz/make_seeds.py writes (so the format and the seeds agree)."""
    spec = importlib.util.spec_from_file_location("make_seeds", fuzz_core.SEEDS.parent / "make_seeds.py")
    seeds = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(seeds)
    on_disk = {p.name: p.read_bytes() for p in fuzz_core.SEEDS.iterdir()}
    assert on_disk == seeds.SEEDS
