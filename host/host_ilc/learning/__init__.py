"""Learning: the ILC laws and what serves them. Arrays in, arrays out.

- :mod:`~host_ilc.learning.laws`: the paper's D²-type law (eq. 17) and the better ones (P, PD, inverse,
  gradient, norm-optimal, adaptive), made by name with :func:`~host_ilc.learning.laws.make_law`;
- :mod:`~host_ilc.learning.identify`: system identification, the model fitted to recorded trials;
- :mod:`~host_ilc.learning.best_input`: the best LUT on a plant (the floor) and what limits it;
- :mod:`~host_ilc.learning.lifted`: lifted (Toeplitz) forms of a sampled model;
- :mod:`~host_ilc.learning.analysis`: convergence of a law on a plant before any trial;
- :mod:`~host_ilc.learning.robustness`: mismatched robots drawn around the nominal one;
- :mod:`~host_ilc.learning.constraints`: the voltage limits every input is projected onto;
- :mod:`~host_ilc.learning.filters`: the zero-phase Q-filter;
- :mod:`~host_ilc.learning.simulate`: trial-by-trial learning on the simulated robot;
- :mod:`~host_ilc.learning.stepping`: step-level control of a crawl: the pursuit and run-to-run learning;
- :mod:`~host_ilc.learning.metrics`: the paper's MAER, and the floor measurement noise puts under it;
- :mod:`~host_ilc.learning.names`: the laws' and domains' names (standard library only, for the parsers).

Imports :mod:`host_ilc.robot` and the base; never the device, the firmware or the lab.
"""
