"""The robot: what the DEA crawling robot is and does, in the paper's units (cm, kV, N, s, kg).

- :mod:`~host_ilc.robot.units`: the one place units are converted;
- :mod:`~host_ilc.robot.params`: plant parameters (Table 1 and the default robot, ``presets/``), checked;
- :mod:`~host_ilc.robot.model`: the linear state space of eq. 6–12 and its sampled form;
- :mod:`~host_ilc.robot.plant`: the nonlinear voltage-driven plant (eq. 3–5: friction, dead zone, Vmax);
  :mod:`~host_ilc.robot.plant_kernel`: its integration loop compiled with the host's C compiler (the same doubles);
- :mod:`~host_ilc.robot.playback`: how the firmware plays a LUT (knot interpolation, codes, Vmax) into the plant;
- :mod:`~host_ilc.robot.dynamics`: the simulated robot's dynamics, trial by trial: the plug-in protocol, host-ilc's
  model and robots outside it (hysteresis, drift, variation, carried creep, ...; ``docs/robots.md``);
- :mod:`~host_ilc.robot.voltage`: eq. 14 and 16, between the virtual input u and the voltage;
- :mod:`~host_ilc.robot.trajectory`: the paper's S (eq. 28) and M (eq. 29) and CSV references;
- :mod:`~host_ilc.robot.gait`: which feet hold during a trial, chosen per run, in trial time; ``gaits.toml``, the
  gait library (the paper's periodic movement and one gait per step heading);
- :mod:`~host_ilc.robot.planar`: the planar crawling model: how the stroke and the holding feet move the robot.

Imports only the base (:mod:`host_ilc.errors`, :mod:`host_ilc.atomic`, :mod:`host_ilc.cache`). Pure functions
and values: no I/O but reading parameter, trajectory and gait files, and building the plant's kernel once.
"""
