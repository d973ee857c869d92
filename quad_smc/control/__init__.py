"""Everything between a sample and a motor command: estimator, laws, mixer, supervisor, the controller runtime."""
