"""A bounded fuzzing run of the firmware core in CI (bench/fuzz_core.py runs it longer): libFuzzer with ASan
and UBSan over the frame decoder and the state machine, with a checker that sees every output write and holds
every verified table to the bytes the host sent for its name.

Its sensitivity is proved too: with each of three core mutants planted (COMMIT's CRC check off, the running
CRC kept over a stale chunk, uploads accepted while busy), the fuzzer finds it within CI's 60 s, and the input
it stops on passes on the real core (so it is the mutant it found, not a checker that cries wolf).
"""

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
    _need_clang()
    rc, stats = fuzz_core.run(SECONDS, fuzz_core.ROOT / "examples" / "robot.toml", tmp_path / "artifacts")
    assert rc == 0, f"the checker or a sanitizer found a bug; input in {tmp_path / 'artifacts'}:\n{stats['log_tail']}"
    assert int(stats["number_of_executed_units"]) > 1000  # it ran, from the seeds


def _need_clang():
    if fuzz_core.clang() is None:
        if os.environ.get("CI"):
            pytest.fail("CI must install clang and libclang-rt-14-dev for the fuzzing run (.ci/run)")
        pytest.skip("needs clang with libFuzzer (apt-get install clang libclang-rt-14-dev)")


@pytest.mark.slow
@pytest.mark.parametrize("mutant", sorted(fuzz_core.MUTANTS))
def test_the_fuzzer_finds_each_planted_core_mutant(mutant, tmp_path):
    _need_clang()
    rc, stats = fuzz_core.run(SECONDS, fuzz_core.ROOT / "examples" / "robot.toml", tmp_path / "artifacts",
                              mutant=mutant)  # fmt: skip
    assert rc != 0 and "crash" in stats, (
        f"{SECONDS} s of fuzzing did not find the {mutant} mutant:\n{stats['log_tail']}"
    )
    real = fuzz_core.build(fuzz_core.ROOT / "examples" / "robot.toml", tmp_path / "real")
    assert fuzz_core.replay(real, Path(stats["crash"]), tmp_path) == 0, "the input also fails on the real core"


def test_the_checker_catches_a_stale_chunk_by_the_host_s_table(tmp_path):
    """The hand-written script of the stale-chunk defect: slot 0 uploaded, then BEGIN 1, chunks 0 and 1 of
    slot 1, chunk 0 of slot 0 (stale), chunk 2 of slot 1, COMMIT 1. The real core refuses the COMMIT; with the
    running CRC kept over the stale chunk it verifies a table that is not slot 1's, and the checker aborts."""
    _need_clang()
    seeds = _seeds()
    script = (seeds.define(0, 70, 1) + seeds.define(1, 70, 2) + seeds.chunked(0, 70)
              + bytes([0x35, 1, 0x36, 1, 0, 0x36, 1, 1, 0x36, 0, 0, 0x36, 1, 2, 0x37, 1]))  # fmt: skip
    config = fuzz_core.ROOT / "examples" / "robot.toml"
    assert fuzz_core.replay(fuzz_core.build(config, tmp_path / "real"), script, tmp_path / "a") == 0
    mutant = fuzz_core.build(config, tmp_path / "mutant", "stale-chunk-crc-reset-off")
    assert fuzz_core.replay(mutant, script, tmp_path / "b") != 0


def _seeds():
    spec = importlib.util.spec_from_file_location("make_seeds", fuzz_core.SEEDS.parent / "make_seeds.py")
    seeds = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(seeds)
    return seeds


def test_the_seeds_are_the_ones_the_script_makes():
    """The corpus in the repo is what tests/fuzz/make_seeds.py writes (so the format and the seeds agree)."""
    seeds = _seeds()
    on_disk = {p.name: p.read_bytes() for p in fuzz_core.SEEDS.iterdir()}
    assert on_disk == seeds.SEEDS
