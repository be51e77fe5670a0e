"""Where the reachability grid's surplus cells are (fourth pass, docs/reachability.md):
per robot and start state, the surplus cells (no Monte Carlo point) by distance
from the nearest reached cell, the final ball radii, and (fixed bases only) the
cell count with every ball shrunk by delta (analysis only, NOT conservative).

  python -m analysis.reachability_surplus lwr,youbot,omnirob_lwr 40000 2
"""
import sys, time, numpy as np
from scipy import ndimage
from analysis.reachability_montecarlo import monte_carlo_reached_points
from analysis.reachability_robots import make_robot
from systems.reachability import ReachabilityGridConfig, ReachabilityGridSystem
import systems.reachability_kernels as K
names = sys.argv[1].split(","); motions = int(sys.argv[2]); starts = int(sys.argv[3]) if len(sys.argv) > 3 else 1
cap = {}
orig = K.mark_balls_levels
def wrap(grid, lo, p, t, r, s, levels):
    cap['p'], cap['t'], cap['r'] = p.copy(), t.copy(), r.copy()
    return orig(grid, lo, p, t, r, s, levels)
import systems.reachability as RM
RM.kernels.mark_balls_levels = wrap
for name in names:
    rng = np.random.default_rng(7)
    robot = make_robot(name)
    sysm = ReachabilityGridSystem(robot.plant, robot.scene_graph, [robot.instance], ReachabilityGridConfig())
    ctx = robot.plant.CreateDefaultContext()
    for start in range(starts):
        q0 = robot.random_state(rng)
        pW, tt = monte_carlo_reached_points(robot.plant, robot.scene_graph, [robot.instance], q0, 0.5, motions, 4, rng)
        robot.plant.SetPositions(ctx, q0)
        g = sysm.sweep_model.compute(ctx)
        P, T, R = cap['p'], cap['t'], cap['r']
        reach = np.isfinite(g.min_time)
        idx = g.cell_index(pW) - g.lower_index
        mc = np.zeros_like(reach); mc[idx[:,0], idx[:,1], idx[:,2]] = True
        surplus = reach & ~mc
        d = ndimage.distance_transform_edt(~mc)
        ds = d[surplus]
        print(f"== {name} start {start}: grid {reach.sum()} reached {mc.sum()} ratio {reach.sum()/mc.sum():.3f} misses {int((g.min_time_at(pW)>tt+1e-12).sum())}")
        print("  surplus cells by distance to nearest reached cell (cells):",
              {k: int(((ds > k-0.5) & (ds <= k+0.5)).sum()) if k < 4 else int((ds > 3.5).sum()) for k in (1,2,3,4)},
              " (1=face,1.4=edge,1.7=corner ->1; 2..)")
        print("  surplus with d<=1.75 (touch reached):", int((ds<=1.75).sum()), "frac", round(float((ds<=1.75).mean()),3))
        print(f"  final balls {len(R)}, r quantiles 10/50/90/max: {np.quantile(R,[.1,.5,.9,1]).round(3)}")
        # sensitivity of cell count to radius
        s = g.resolution
        for delta in ((0.01, 0.02, 0.04) if not sysm.sweep_model.grid_translations else ()):
            G = np.full(g.min_time.shape, np.inf)
            orig(G, g.lower_index, P, T, np.maximum(R - delta, 1e-9), s, sysm.sweep_model.time_levels)
            # apply x/y dilation: skip (LWR/youBot?) -> only valid for fixed base
            n = np.isfinite(G).sum()
            miss = int((np.isfinite(G) < mc).sum())
            print(f"  r-{delta}: cells {n} ({n/mc.sum():.3f}), MC-reached cells lost {miss}")
        # fixed base body share: cells marked by balls with t==0
        G0 = np.full(g.min_time.shape, np.inf)
        sel = T == 0
        orig(G0, g.lower_index, P[sel], T[sel], R[sel], s, sysm.sweep_model.time_levels)
        print(f"  cells marked by t=0 balls: {np.isfinite(G0).sum()}, of them surplus {int((np.isfinite(G0)&surplus).sum())}")
