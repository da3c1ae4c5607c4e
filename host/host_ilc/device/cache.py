"""Where the device side's builds are cached: :func:`host_ilc.cache.cache_dir` (the one rule, shared with the
robot room's compiled plant kernel)."""

from host_ilc.cache import cache_dir

__all__ = ["cache_dir"]
