"""``python -m quad_smc.cli``: the same as ``quad-smc``."""
import sys

from .main import main

sys.exit(main())
