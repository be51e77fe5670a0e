"""Recorded sensor data in and out: ROS 1 / ROS 2 bags written from a
running diagram and played back into the same diagrams, and converters that
turn real depth frames (organised ``.pcd``, depth TIFF/PNG sequences) and
OctoMap ``.bt`` maps into inputs of the monitor. See docs/recording.md."""
