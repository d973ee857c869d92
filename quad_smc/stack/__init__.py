"""The flight stack described once: its arguments, the names of its nodes, executors and controllers, the nodes'
parameters, the command line's option types."""
