"""ROS 2 plumbing the nodes share: the node base, executors, lockstep and codecs, and the commands
that drive a running stack (fly, service calls, check-driver)."""
