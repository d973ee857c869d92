"""Where the vehicle goes: the position tracker, the geofence and the tracker runtime."""
