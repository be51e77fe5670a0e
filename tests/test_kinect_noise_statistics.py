"""The compiled Kinect noise model against the model it replaced (numpy's
normal stream, tests/reference/kinect_noise_numpy.py) on synthetic scenes
of known geometry: the random streams differ, the statistics must not.

Scene: fronto-parallel bands at known depths (per-depth bias, spread and
invalid share, the last band close enough to max_range that noise pushes
some pixels out) and planes tilted about the camera's y axis (the
incidence-angle dependence of the valid share). Tolerances are 4 standard
errors of the compared estimates (so a fixed-seed test fails by chance
with odds below 1e-4 per comparison); the KS p-value floor is 1e-3."""

import math

import numpy as np
import pytest
from scipy import stats

from closerange.systems.perception.depth_camera import (
    DepthCameraConfig,
    KinectNoise,
    pixel_ray_directions,
)
from tests.reference.kinect_noise_numpy import reference_noisy_depth

DEPTHS = (0.9, 1.5, 2.5, 3.5, 3.96)  # [m]; σ(3.96) = 2.5 cm near 4 m
FRAMES = (0.0, 1 / 30.0)  # two frames: two independent draws each


def banded_scene(cfg):
    """(z (H, W), band index (H, W)): one vertical band per depth."""
    band = (
        np.arange(cfg.width)[None, :] * len(DEPTHS) // cfg.width
    ) * np.ones((cfg.height, 1), dtype=int)
    return np.asarray(DEPTHS, dtype=np.float32)[band], band


def samples(cfg, z, seed, fn):
    """Stacked (frames, H, W) outputs of fn(cfg, z, t, seed)."""
    return np.stack([fn(cfg, z, t, seed) for t in FRAMES])


def compiled(cfg, z, t, seed):
    return KinectNoise(cfg).noisy_depth(z, t, seed)


def assert_same_distribution(new, ref, what):
    """Mean and std within 4 standard errors, KS p > 1e-3."""
    n_new, n_ref = len(new), len(ref)
    se_mean = math.sqrt(new.var() / n_new + ref.var() / n_ref)
    assert abs(new.mean() - ref.mean()) < 4 * se_mean, what
    # Standard error of a std estimate ≈ s / sqrt(2n).
    se_std = ref.std() * math.sqrt(1 / (2 * n_new) + 1 / (2 * n_ref))
    assert abs(new.std() - ref.std()) < 4 * se_std, what
    assert stats.ks_2samp(new, ref).pvalue > 1e-3, what


def assert_same_share(k_new, n_new, k_ref, n_ref, what):
    """Two proportions within 4 standard errors (plus one count)."""
    p = (k_new + k_ref) / (n_new + n_ref)
    se = math.sqrt(p * (1 - p) * (1 / n_new + 1 / n_ref))
    assert abs(k_new / n_new - k_ref / n_ref) <= 4 * se + 1 / n_new, what


@pytest.mark.parametrize("quantised", [True, False])
def test_per_depth_bias_spread_and_invalid_share_match_the_reference(
    quantised,
):
    cfg = DepthCameraConfig()  # 640 × 480, range [0.8, 4.0] m
    if not quantised:
        cfg.noise.quantization_q = 0.0
    z, band = banded_scene(cfg)
    new = samples(cfg, z, 3, compiled)
    ref = samples(cfg, z, 3, reference_noisy_depth)
    for b, z_true in enumerate(DEPTHS):
        m = np.broadcast_to(band == b, new.shape)
        n = np.count_nonzero(m)
        valid_new, valid_ref = np.isfinite(new) & m, np.isfinite(ref) & m
        what = f"z = {z_true} m, quantised = {quantised}"
        assert_same_share(n - valid_new.sum(), n, n - valid_ref.sum(), n, what)
        assert_same_distribution(
            new[valid_new] - z_true, ref[valid_ref] - z_true, what
        )
    # The last band loses pixels beyond max_range: the share is tested.
    last = np.broadcast_to(band == len(DEPTHS) - 1, new.shape)
    assert 0.005 < np.mean(~np.isfinite(new[last])) < 0.2


def tilted_plane(cfg, angle_deg, distance=2.0):
    """z depth of the plane through (0, 0, distance) whose normal makes
    ``angle_deg`` with the optical axis (rotated about S's y axis)."""
    a = math.radians(angle_deg)
    n = np.array([math.sin(a), 0.0, -math.cos(a)])
    d = pixel_ray_directions(cfg.camera_info())
    return ((n @ [0.0, 0.0, distance]) / (d @ n)).astype(np.float32)


@pytest.mark.parametrize("angle_deg", [0.0, 45.0, 70.0, 76.0, 84.0])
def test_incidence_angle_dependence_matches_the_reference(angle_deg):
    """Grazing planes: the valid share follows the pixels' incidence angle
    (the 80° limit cuts through the 76° and 84° planes, whose pixels see
    it at ±(fov/2) around the nominal angle), and the noise on the valid
    pixels is the reference's."""
    cfg = DepthCameraConfig(max_range=6.0, clipping_far=10.0)
    z = tilted_plane(cfg, angle_deg)
    new = samples(cfg, z, 5, compiled)
    ref = samples(cfg, z, 5, reference_noisy_depth)
    n = new.size
    k_new, k_ref = (
        np.count_nonzero(np.isfinite(new)),
        np.count_nonzero(np.isfinite(ref)),
    )
    assert_same_share(k_new, n, k_ref, n, f"{angle_deg}°")
    if angle_deg in (76.0, 84.0):
        assert 0.02 < k_new / n < 0.98  # the incidence limit bites
    zz = np.broadcast_to(z, new.shape)
    both = np.isfinite(new) & np.isfinite(ref)
    # Relative error: σ varies with z across a tilted plane.
    sigma = cfg.noise.sigma(zz[both])
    assert_same_distribution(
        (new[both] - zz[both]) / sigma,
        (ref[both] - zz[both]) / sigma,
        f"{angle_deg}°",
    )


def test_normal_stream_is_standard_normal_and_uncorrelated():
    """Quantisation off, σ constant: (measured − true)/σ is the stream's
    normal draws. One-sample KS against N(0, 1), the Gaussian tail shares
    (the ziggurat's tail starts at 3.44), no correlation between
    neighbouring pixels or successive frames (|r| < 4/√n)."""
    cfg = DepthCameraConfig(max_range=6.0)
    cfg.noise.quantization_q = 0.0
    cfg.noise.sigma_b = 0.0  # σ = sigma_a everywhere
    z = np.full((cfg.height, cfg.width), 2.5, dtype=np.float32)
    noise = KinectNoise(cfg)
    x = (
        noise.noisy_depth(z, 0.0, 9).astype(np.float64) - 2.5
    ) / cfg.noise.sigma_a
    y = (
        noise.noisy_depth(z, 1 / 30.0, 9).astype(np.float64) - 2.5
    ) / cfg.noise.sigma_a
    n = x.size
    # float32 depth rounds 2.5 m ± 1 mm to 0.24 µm = 2e-4 σ: far below the
    # KS statistic's resolution at n = 307200 (≈ 3e-3).
    assert stats.kstest(x.ravel(), "norm").pvalue > 1e-3
    for t in (2.0, 3.0, 3.5):
        p = 2 * stats.norm.sf(t)
        share = np.mean(np.abs(x) > t)
        assert abs(share - p) < 4 * math.sqrt(p * (1 - p) / n) + 1 / n
    r_pixels = np.corrcoef(x[:, 1:].ravel(), x[:, :-1].ravel())[0, 1]
    r_frames = np.corrcoef(x.ravel(), y.ravel())[0, 1]
    assert abs(r_pixels) < 4 / math.sqrt(n)
    assert abs(r_frames) < 4 / math.sqrt(n)
