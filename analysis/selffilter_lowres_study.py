"""Study: a half-resolution virtual render with conservative upsampling for
the depth self-filter (a performance study). Not adopted; see
docs/perception.md.

The padded robot-only image is rendered by VTK at (W/2, H/2) and brought
back to W × H conservatively: each full-resolution pixel takes the
*minimum* (nearest robot) depth of the 3 × 3 low-resolution pixels around
its own, so the padded silhouette only grows (by ≤ 2 px) and the robot is
never pushed back. Everything else is the filter with
``static_render_cache: false`` (full padded render every frame, unpadded
robot ray-cast). On the evidence scenes
(closerange.analysis.selffilter_evidence: the
OmniRob's two mast Kinects at 640 × 480, noise on, the human's palm
touching an arm link) it reports accuracy against the label image for the
full and the half-resolution render, and the two renders' CPU time.

    python -m closerange.analysis.selffilter_lowres_study [--configs 20]
"""

import argparse
import statistics
import time

import numpy as np
from pydrake.geometry import DepthRenderCamera, RenderCameraCore
from pydrake.systems.sensors import CameraInfo

from closerange.analysis.selffilter_eval import (
    ROBOT_DIRECTIVES,
    SCENE_DIRECTIVES,
    FilterHarness,
    directives_from_yaml,
    omnirob_cameras,
)
from closerange.analysis.selffilter_evidence import (
    ROBOT,
    joint_velocity,
    touching_configurations,
)
from closerange.systems.perception import self_filter as sf
from closerange.systems.perception.self_filter import SelfFilterConfig


def half_resolution_camera(render_camera):
    """The render camera at (W/2, H/2): low-resolution pixel U covers full
    pixels 2U, 2U + 1 (back-projection cx' = (cx − 0.5)/2, f' = f/2; the
    renderer's principal point is +0.5 px, see render_camera_info)."""
    core = render_camera.core()
    info = core.intrinsics()
    cx, cy = info.center_x() - 0.5, info.center_y() - 0.5
    low = CameraInfo(
        info.width() // 2,
        info.height() // 2,
        info.focal_x() / 2,
        info.focal_y() / 2,
        (cx - 0.5) / 2 + 0.5,
        (cy - 0.5) / 2 + 0.5,
    )
    return DepthRenderCamera(
        RenderCameraCore(
            core.renderer_name(),
            low,
            core.clipping(),
            core.sensor_pose_in_camera_body(),
        ),
        render_camera.depth_range(),
    )


def min_upsample(z_low):
    """(2h, 2w) from (h, w): per full pixel the minimum over the 3 × 3
    low-resolution pixels around its own (edge-padded)."""
    h, w = z_low.shape
    pad = np.pad(z_low, 1, mode="edge")
    m = np.full((h, w), np.inf, np.float32)
    for dv in range(3):
        for du in range(3):
            m = np.minimum(m, pad[dv : dv + h, du : du + w])
    return np.repeat(np.repeat(m, 2, axis=0), 2, axis=1)


def classify_low(harness, k):
    """Classes of filter k (inputs already set by harness.classify) with
    the half-resolution padded render; and its render CPU time [s]."""
    f = harness.filters[k]
    clf = f.GetSubsystemByName(
        f"self_filter_classifier_{f.camera_config.name}"
    )
    ctx = clf.GetMyContextFromRoot(harness.context)
    query = clf._query_ports[0].Eval(ctx)
    camera = half_resolution_camera(clf._render_camera)
    c0 = time.process_time()
    z_low = query.RenderDepthImage(
        camera, clf._parent_frame_ids[0], clf._X_PbC(ctx)
    ).data[:, :, 0]
    z_p = min_upsample(z_low).ravel()
    t = time.process_time() - c0
    cfg = clf._config
    z_m = np.ascontiguousarray(
        clf._depth_port.Eval(ctx).data, dtype=np.float32
    ).ravel()
    classes = sf._filter_pixels_cast(
        z_m,
        np.ascontiguousarray(z_p),
        clf._d_scaled,
        clf._d_norm,
        cfg.padding,
        cfg.tolerance,
        cfg.tolerance_quadratic,
        cfg.behind_robot_is_robot,
        *clf._cast_poses(ctx),
    )[0]
    return classes.reshape(z_low.shape[0] * 2, z_low.shape[1] * 2), t


def run(n_configs=20, latencies_ms=(0, 33), seed=3):
    directives = directives_from_yaml(
        ROBOT_DIRECTIVES[ROBOT]
    ) + directives_from_yaml(SCENE_DIRECTIVES)
    cams = omnirob_cameras(640, 480, noise=True, seed=seed)
    h = FilterHarness(
        directives,
        [ROBOT],
        cams,
        SelfFilterConfig(
            robot_model_instances=[ROBOT],
            padding=0.02,
            static_render_cache=False,
        ),
    )
    rng = np.random.default_rng(seed)
    configs = touching_configurations(h, n_configs, rng)
    hand_label = int(
        h.plant.GetBodyByName(
            "hand_r", h.plant.GetModelInstanceByName("human")
        ).index()
    )
    # [valid, robot→obstacle, obstacle→robot, hand, hand swallowed]
    stats = {
        (m, L): np.zeros(5, np.int64)
        for m in ("full", "half")
        for L in latencies_ms
    }
    t_full, t_half = [], []
    for c, (q, q_human, _) in enumerate(configs):
        v = joint_velocity(h.plant, rng)
        h.set_positions({ROBOT: q, "human": q_human})
        frames = [
            h.measure(k, time=c / 30.0, seed=seed) for k in range(len(cams))
        ]
        for L in latencies_ms:
            for k, (depth, labels) in enumerate(frames):
                a, _ = h.classify(k, depth, q - v * (L * 1e-3))
                b, t = classify_low(h, k)
                t_half.append(t)
                f = h.filters[k]
                clf = f.GetSubsystemByName(
                    f"self_filter_classifier_{f.camera_config.name}"
                )
                ctx = clf.GetMyContextFromRoot(h.context)
                c0 = time.process_time()
                clf._query_ports[0].Eval(ctx).RenderDepthImage(
                    clf._render_camera,
                    clf._parent_frame_ids[0],
                    clf._X_PbC(ctx),
                )
                t_full.append(time.process_time() - c0)
                valid = np.isfinite(depth)
                robot = np.isin(labels, h.robot_labels)
                hand = labels == hand_label
                for mode, cls in (("full", a), ("half", b)):
                    stats[(mode, L)] += [
                        np.count_nonzero(valid),
                        np.count_nonzero(valid & robot & (cls == 2)),
                        np.count_nonzero(valid & ~robot & (cls == 1)),
                        np.count_nonzero(valid & hand),
                        np.count_nonzero(valid & hand & (cls == 1)),
                    ]
    print(
        f"{len(configs)} configurations x {len(cams)} cameras, 2 cm "
        f"padding; padded render CPU median: full "
        f"{1e3 * statistics.median(t_full):.2f} ms, half + upsampling "
        f"{1e3 * statistics.median(t_half):.2f} ms"
    )
    print(
        "| render | latency [ms] | correct | robot→obst. | obst.→robot | "
        "hand swallowed |"
    )
    print("|---|---|---|---|---|---|")
    for (mode, L), s in stats.items():
        print(
            f"| {mode} | {L} | {1 - (s[1] + s[2]) / s[0]:.3%} | "
            f"{s[1] / s[0]:.3%} | {s[2] / s[0]:.3%} | "
            f"{s[4] / max(s[3], 1):.1%} |"
        )
    return stats


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--configs", type=int, default=20)
    run(parser.parse_args().configs)
