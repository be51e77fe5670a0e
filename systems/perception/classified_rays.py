"""The sensor-independent measurement that every depth sensor hands on.

Seed §3.2: "All kinds of depth sensors ... are modelled in a generalized way by
a ray based model." A :class:`ClassifiedRays` holds one frame of a sensor's
rays, in the sensor frame S (origin at the sensor's optical centre), each with
its measured range and its class from the robot self-filter. Cameras and laser
scanners both produce it; the octree fuser consumes it.
"""

import dataclasses

import numpy as np

# Ray classes (uint8). INVALID rays (no return, NaN, zero, out of range,
# grazing)
# carry no information: they never create free space.
INVALID = np.uint8(0)
ROBOT = np.uint8(1)
OBSTACLE = np.uint8(2)
RAY_CLASS_NAMES = {0: "invalid", 1: "robot", 2: "obstacle"}


@dataclasses.dataclass
class ClassifiedRays:
    """One frame of classified rays of a depth sensor, in the sensor frame S.

    Attributes:
      directions_S: (N, 3) float64 unit vectors from the sensor origin, in S.
      ranges: (N,) float64 Euclidean distance [m] from the origin to the
        measured point along the ray (not the camera's z depth); NaN where
        the class is INVALID.
      classes: (N,) uint8, one of INVALID, ROBOT, OBSTACLE.
      min_range, max_range: the sensor's valid range [m].
      time: simulation time [s] at which the frame was captured (-inf: no
        frame yet).
      sensor_name: for messages and fault reports.
      image_shape: (height, width) for a camera (rays in row-major pixel
        order), (1, N) for a laser scanner.
      sequence: the sensor's frame number (a ROS header seq, or the index
        of the capture instant of a periodic sensor); -1: not known.
      period: [s] the sensor's nominal frame period (NaN: not known).
      fault: why the frame could not be classified (the self-filter's
        ``FILTER_*`` codes; 0 = classified). A faulted frame has every ray
        INVALID.
    """

    directions_S: np.ndarray
    ranges: np.ndarray
    classes: np.ndarray
    min_range: float
    max_range: float
    time: float
    sensor_name: str = ""
    image_shape: tuple = (1, 0)
    sequence: int = -1
    period: float = float("nan")
    fault: int = 0

    def __post_init__(self):
        n = len(self.ranges)
        if self.directions_S.shape != (n, 3) or self.classes.shape != (n,):
            raise ValueError(
                f"ClassifiedRays({self.sensor_name!r}): directions_S "
                f"{self.directions_S.shape}, ranges ({n},) and classes "
                f"{self.classes.shape} must describe the same N rays"
            )
        if self.classes.dtype != np.uint8:
            raise ValueError(
                f"ClassifiedRays({self.sensor_name!r}): classes dtype "
                f"{self.classes.dtype}, expected uint8"
            )

    def points_S(self, ray_class):
        """(M, 3) measured points of the rays of one class, in S."""
        mask = self.classes == ray_class
        return self.directions_S[mask] * self.ranges[mask, np.newaxis]

    def count(self, ray_class):
        return int(np.count_nonzero(self.classes == ray_class))
