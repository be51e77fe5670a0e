"""Sensor placement: the coverage of the close range and its search."""
