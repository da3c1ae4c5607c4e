"""The compiled plant loop (robot/plant_kernel.c) gives the Python loop's doubles, bit for bit."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from host_ilc.learning.robustness import draw_mismatch
from host_ilc.robot import plant_kernel
from host_ilc.robot.params import DEAParams
from host_ilc.robot.plant import VoltagePlant

needs_kernel = pytest.mark.skipif(plant_kernel.load() is None, reason=f"no compiled kernel: {plant_kernel.unavailable}")


def volts_sequences(rng, n):
    t = np.arange(n) * 1e-3
    yield np.clip(3.2 * np.sin(np.pi * t / t[-1]) ** 2 + 0.05 * rng.standard_normal(n), 0.0, None)
    yield rng.uniform(0.0, 3.6, n)  # chattering input: many stick/slip events, and the clamp at Vmax
    yield np.where((t % 2.0) < 1.0, 3.0, 0.0)  # steps: breakaway and sticking on the way back
    yield np.full(n, np.nan)  # nan plays as 0 V


@needs_kernel
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("dt", [1e-3, 4e-2])  # one internal step per sample, and 40 of them
def test_compiled_and_python_loops_agree_bit_for_bit(seed, dt):
    rng = np.random.default_rng(seed)
    nominal = DEAParams.preset("default")
    plants = [nominal, draw_mismatch(nominal, 0.3, rng), nominal.replace(zeta=0.0), DEAParams.preset("paper-table1")]
    exercised = []
    for params in plants:
        plant = VoltagePlant(params, dt, require_drivable=False)
        for volts in volts_sequences(rng, 4000 if dt < 1e-2 else 300):
            v = np.clip(np.nan_to_num(volts, nan=0.0), 0.0, params.v_max)
            fast, (slow, end) = plant.run(volts), plant._run_python(v, plant.rest())
            for name in ("x", "xdot", "volts", "force", "stuck"):
                a, b = getattr(fast, name), getattr(slow, name)
                assert a.dtype == b.dtype and np.array_equal(a, b), (params.label, name)
            exercised.append(bool(np.any(slow.stuck) and np.any(~slow.stuck)))
            # a run split in two, the second from the first's end state, is the same run, in both loops
            cut = v.size // 3
            for loop in (plant.run_from, plant._run_python):
                head, mid = loop(v[:cut], plant.rest())
                tail, end_split = loop(v[cut:], mid)
                assert np.array_equal(np.concatenate([head.x, tail.x]), fast.x), params.label
                assert np.array_equal(np.concatenate([head.stuck, tail.stuck]), fast.stuck)
                assert end_split == end
    assert any(exercised)  # the cases reach both sticking and sliding


def test_without_a_compiler_the_python_loop_runs(tmp_path):
    """HOST_ILC_PLANT_KERNEL=python (or no compiler) runs the Python loop, with the same answer."""
    code = (
        "import numpy as np; from host_ilc.robot import plant_kernel; from host_ilc.robot.params import DEAParams;"
        "from host_ilc.robot.plant import VoltagePlant;"
        "p = VoltagePlant(DEAParams.preset('default'), 1e-3);"
        "x = p.run(np.linspace(0, 3.3, 3000)).x; print(plant_kernel.unavailable); print(repr(float(x.sum())))"
    )
    env = {**os.environ, "HOST_ILC_PLANT_KERNEL": "python"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    reason, total = out.stdout.split("\n")[:2]
    assert reason == "HOST_ILC_PLANT_KERNEL=python"
    x = VoltagePlant(DEAParams.preset("default"), 1e-3).run(np.linspace(0, 3.3, 3000)).x
    assert float(total) == float(x.sum())


def test_a_broken_compiler_is_reported_not_raised(tmp_path, monkeypatch):
    bad = tmp_path / "cc"
    bad.write_text("#!/bin/sh\necho 'cc: error: no such thing' >&2\nexit 1\n")
    bad.chmod(0o755)
    monkeypatch.setenv("CC", str(bad))
    monkeypatch.setenv("HOST_ILC_CACHE", str(tmp_path / "cache"))
    with pytest.raises(OSError, match="no such thing"):
        plant_kernel.build()
