"""Fuzz the firmware core (frame decoder and protocol state machine) with libFuzzer, ASan and UBSan.

Builds tests/fuzz/fuzz_core.c against the core generated from a robot configuration (with -DHILC_INSPECT, so
the checker can see the LUT state; the firmware itself never has it), then runs libFuzzer from the seeds in
tests/fuzz/corpus for a bounded time. The checker aborts on any output above the Vmax code, any output, foot
or enable on outside a trial of a verified table, a table changed during a trial, or anything left on after
a trial ends, and on any verified table that is not the one its name says (the codes the host sent for that
name). Prints the executions, their rate and the coverage; exit 1 on a finding (the crashing input is kept in
--artifacts). ``--mutant NAME`` plants one of :data:`MUTANTS` in the core: the run must then find it.

Run:  python bench/fuzz_core.py [--seconds 600] [--config examples/robot.toml]
CI runs it for 60 s (tests/test_fuzz_core.py). Needs clang with libFuzzer (Debian: clang, libclang-rt-14-dev).
"""

from __future__ import annotations

import argparse
import hashlib
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HARNESS = ROOT / "tests" / "fuzz" / "fuzz_core.c"
SEEDS = ROOT / "tests" / "fuzz" / "corpus"
SANITIZE = ["-fsanitize=fuzzer,address,undefined", "-fno-sanitize-recover=undefined", "-g", "-O1"]


#: Core mutants the fuzzer must find (tests/test_fuzz_core.py): name -> (generated file, text, replacement).
MUTANTS = {
    # COMMIT verifies a table whatever its CRC-32 as stored
    "commit-crc-off": ("hilc_device.c", "if (stored != lut_crc_expected) {", "if (0 && stored != lut_crc_expected) {"),
    # a chunk over an already-received region keeps the running CRC of what was there before
    "stale-chunk-crc-reset-off": ("hilc_device.c", "            else crc_done = HILC_CRC_OFF;\n", ""),
    # uploads are accepted while a trial is armed or runs
    "busy-off": ("hilc_device.c", "if (busy()) { error(type, seq, HILC_ERROR_CODE_BUSY, 0); return; }", ""),
}


def clang() -> str | None:
    return shutil.which("clang") or shutil.which("clang-14")


def build(config_path: Path, out: Path, mutant: str | None = None) -> Path:
    """Generate the core for ``config_path`` into ``out`` (with one of :data:`MUTANTS` planted, if named) and
    compile the fuzz target; returns its path."""
    from host_ilc.firmware.codegen import CORE_UNITS, generate_firmware
    from host_ilc.firmware.robotconfig import RobotConfig

    cc = clang()
    if cc is None:
        raise SystemExit("fuzzing needs clang with libFuzzer: apt-get install clang libclang-rt-14-dev")
    out.mkdir(parents=True, exist_ok=True)
    generate_firmware(RobotConfig.from_toml(config_path), out)
    if mutant is not None:
        name, text, replacement = MUTANTS[mutant]
        source = (out / name).read_text()
        if source.count(text) != 1:
            raise SystemExit(f"mutant {mutant}: {text!r} is not once in the generated {name}; update MUTANTS")
        (out / name).write_text(source.replace(text, replacement))
    shutil.copy(HARNESS, out / HARNESS.name)
    common = [cc, *SANITIZE, "-std=c99", "-Wall", "-Wextra", "-Werror", "-DHILC_INSPECT", "-I", str(out)]
    # the table setter is renamed in its own unit, so every call of the core goes through the checker's
    table = subprocess.run([*common, "-c", "hilc_table.c", "-Dhilc_table_set=hilc_table_set_real", "-o", "table.o"],
                           cwd=out, capture_output=True, text=True)  # fmt: skip
    units = [u for u in CORE_UNITS if u != "hilc_table.c"]
    exe = out / "fuzz_core"
    link = subprocess.run([*common, *units, "table.o", HARNESS.name, "-o", exe.name], cwd=out, capture_output=True,
                          text=True) if table.returncode == 0 else table  # fmt: skip
    if link.returncode != 0:
        raise SystemExit(f"building the fuzz target failed:\n{link.stderr}")
    return exe


def run(seconds: int, config_path: Path, artifacts: Path, seed: int = 1, mutant: str | None = None) -> tuple[int, dict]:
    """Fuzz for ``seconds`` (the core with ``mutant`` planted, if given); returns (libFuzzer's exit status, its
    final stats, with ``crash``: the path of the input it stopped on, if any)."""
    key = hashlib.sha256(HARNESS.read_bytes() + config_path.read_bytes()).hexdigest()[:12]
    work = Path(tempfile.mkdtemp(prefix=f"host-ilc-fuzz-{key}-"))
    exe = build(config_path, work / "build", mutant)
    corpus = work / "corpus"  # libFuzzer adds what it finds here; the seeds in the repo stay as they are
    corpus.mkdir()
    artifacts.mkdir(parents=True, exist_ok=True)
    cmd = [str(exe), f"-max_total_time={seconds}", f"-seed={seed}", "-print_final_stats=1", "-max_len=4096",
           f"-artifact_prefix={artifacts}/", "-timeout=10", str(corpus), str(SEEDS)]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True)
    stats = dict(re.findall(r"^stat::(\w+):\s+(\d+)", proc.stderr, flags=re.M))
    cov = re.findall(r"cov: (\d+) ft: (\d+)", proc.stderr)
    if cov:
        stats["cov"], stats["ft"] = cov[-1]
    stats["log_tail"] = "\n".join(proc.stderr.splitlines()[-30:])
    crash = re.search(r"Test unit written to (\S+)", proc.stderr)
    if crash:
        stats["crash"] = crash.group(1)
    found = re.findall(r"^#(\d+)", proc.stderr, flags=re.M)
    if found:
        stats["last_unit"] = found[-1]
    shutil.rmtree(work, ignore_errors=True)
    return proc.returncode, stats


def replay(exe: Path, script: Path | bytes, work: Path) -> int:
    """Run the built target ``exe`` on one input (a file, or the bytes of one); its exit status (0: no finding)."""
    if isinstance(script, bytes):
        work.mkdir(parents=True, exist_ok=True)
        path = work / "input"
        path.write_bytes(script)
        script = path
    return subprocess.run([str(exe), str(script)], capture_output=True, text=True).returncode


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=int, default=600)
    ap.add_argument("--config", type=Path, default=ROOT / "examples" / "robot.toml")
    ap.add_argument("--artifacts", type=Path, default=Path("fuzz-artifacts"))
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--mutant", choices=sorted(MUTANTS), default=None, help="plant this core mutant (it must be found)")
    args = ap.parse_args(argv)
    rc, stats = run(args.seconds, args.config, args.artifacts.resolve(), args.seed, args.mutant)
    execs = int(stats.get("number_of_executed_units", 0))
    print(f"fuzzed the firmware core ({args.config.name}) for {args.seconds} s: {execs} inputs, "
          f"{int(stats.get('average_exec_per_sec', 0))} per second, coverage {stats.get('cov', '?')} edges "
          f"({stats.get('ft', '?')} features), peak RSS {stats.get('peak_rss_mb', '?')} MB")  # fmt: skip
    if rc != 0:
        print(stats["log_tail"])
        print(f"FINDING: the crashing input is in {args.artifacts}/")
        return 1
    print("no finding: no output above the Vmax code, nothing on outside a trial of a verified table, no table "
          "changed during a trial, everything off after every end")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
