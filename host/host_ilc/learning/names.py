"""The names of the learning laws and their domains, without importing them (standard library only).

The command line builds its parsers from these: ``host-ilc learn --help`` must not pay for numpy.
"""

LAW_NAMES = ("d2", "p", "pd", "inverse", "gradient", "norm-optimal", "adaptive", "model-update")
DOMAINS = ("u", "v2", "v")
