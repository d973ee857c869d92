"""``quad-smc``: the command line, one module per group of commands; ``main`` and ``build_parser`` are its face."""
from .main import build_parser, main

__all__ = ["build_parser", "main"]
