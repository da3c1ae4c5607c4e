import sys

from host_ilc.cli import main

sys.exit(main())
