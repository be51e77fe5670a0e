"""The Kinect model's incidence cosine, written with whole-array numpy.

Independent of the production kernel (systems/perception/depth_camera.py,
``_kinect_frame``): same definition (the normal from the shorter of the two
one-sided differences of back-projected points on each image axis), no
shared code.
"""

import numpy as np


def _shorter_difference(points, valid, axis):
    """Per pixel, the shorter of the forward and backward differences of
    ``points`` (H, W, 3) along ``axis`` between valid pixels; NaN where
    neither neighbour is valid. Ties take the backward difference (the
    kernel visits it first)."""
    h, w = valid.shape
    back = np.full((h, w, 3), np.nan)
    fwd = np.full((h, w, 3), np.nan)
    if axis == 1:
        ok = valid[:, 1:] & valid[:, :-1]
        diff = points[:, 1:] - points[:, :-1]
        back[:, 1:][ok] = diff[ok]
        fwd[:, :-1][ok] = diff[ok]
    else:
        ok = valid[1:] & valid[:-1]
        diff = points[1:] - points[:-1]
        back[1:][ok] = diff[ok]
        fwd[:-1][ok] = diff[ok]
    m_back = np.where(np.isnan(back[..., 0]), np.inf, (back**2).sum(-1))
    m_fwd = np.where(np.isnan(fwd[..., 0]), np.inf, (fwd**2).sum(-1))
    return np.where((m_fwd < m_back)[..., None], fwd, back)


def incidence_cosine(z, directions):
    """|cos| between pixel rays and the estimated surface normal, (H, W);
    NaN where z is invalid (≤ 0, inf, NaN) or an axis has no valid
    neighbour."""
    z = np.asarray(z, dtype=np.float64)
    valid = (z > 0) & (z < np.inf)
    points = np.where(valid[..., None], z[..., None] * directions, np.nan)
    t_u = _shorter_difference(points, valid, axis=1)
    t_v = _shorter_difference(points, valid, axis=0)
    n = np.cross(t_u, t_v)
    nn = np.linalg.norm(n, axis=-1)
    dd = np.linalg.norm(directions, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.abs((n * directions).sum(-1)) / (nn * dd)
    c[~valid | (nn == 0)] = np.nan
    return c
