"""The flight stack described once: its nodes, their parameters, the command line's option types."""
