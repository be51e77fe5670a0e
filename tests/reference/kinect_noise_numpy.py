"""The Kinect noise model as it was before the compiled normal stream
(closerange at d7aea2e), written with whole-array numpy: incidence from
:mod:`tests.reference.kinect_incidence`, ``numpy.random.default_rng([seed,
k]).standard_normal`` for the axial noise, then disparity quantisation and
the valid range. The statistics the production kernel must keep."""

import math

import numpy as np

from closerange.systems.perception.depth_camera import pixel_ray_directions
from tests.reference.kinect_incidence import incidence_cosine


def reference_noisy_depth(config, z_ideal, time, seed):
    """(H, W) float32 depth [m], NaN invalid, for DepthCameraConfig
    ``config``: what KinectNoise.noisy_depth returned at d7aea2e."""
    noise = config.noise
    z = np.asarray(z_ideal, dtype=np.float64)
    cos = incidence_cosine(z, pixel_ray_directions(config.camera_info()))
    cos_min = math.cos(math.radians(noise.max_incidence_angle_deg))
    keep = np.nan_to_num(cos, nan=-1.0) >= cos_min
    out = z.copy()
    if noise.enabled:
        k = int(math.floor(time * config.rate_hz + 1e-6))
        normal01 = np.random.default_rng([int(seed), k]).standard_normal(
            z.shape
        )
        out = out + noise.sigma(z) * normal01
        q = noise.quantization_q
        if q > 0:
            with np.errstate(divide="ignore", invalid="ignore"):
                quantised = 1.0 / (np.round(1.0 / (out * q)) * q)
            out = np.where(out > 0, quantised, out)
    keep &= (out >= config.min_range) & (out <= config.max_range)
    return np.where(keep, out, np.nan).astype(np.float32)
