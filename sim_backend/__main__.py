"""``python -m sim_backend [ARGS]`` is ``hil emulate [ARGS]``."""

import sys

from sim_backend.cli import main

sys.exit(main())
