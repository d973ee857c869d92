"""rosbag2 bags: writing what the recorder receives, reading and analysing flights, recovering a crashed recording."""
