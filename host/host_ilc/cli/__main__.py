"""``python -m host_ilc.cli``: the same as ``host-ilc`` (and ``python -m host_ilc``)."""

import sys

from host_ilc.cli.main import main

sys.exit(main())
