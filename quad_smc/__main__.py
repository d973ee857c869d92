"""``python -m quad_smc``: the same as ``quad-smc``."""
import sys

from .cli.main import main

sys.exit(main())
