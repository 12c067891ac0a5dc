"""Pixels and IMU readings to measurements (bearings, ranges, relative rotations, tracked IDs). OpenCV and filterpy; no I/O. May import control."""
