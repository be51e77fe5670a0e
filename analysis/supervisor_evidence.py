"""The numbers of docs/supervisor.md: the body-region table with the PFL
speed limit each region gives on the OmniRob + LWR's forearm, and the S_p
terms at that state (the benchmark's: a person 0.6 m beside the forearm,
joint 1 at 0.8 rad/s and joint 2 at -0.4 rad/s).

  python -m closerange.analysis.supervisor_evidence

prints them; ``python -m closerange.analysis.evidence supervisor_regions``
writes them into docs/supervisor.md.
"""

import numpy as np

from closerange.analysis.bench_supervisor import supervisor_simulator
from closerange.systems.supervisor.body_regions import (
    ISO_TS_15066_BODY_REGIONS,
)


def _outputs():
    simulator, supervisor = supervisor_simulator()
    simulator.AdvanceTo(0.01)
    context = supervisor.GetMyContextFromRoot(simulator.get_context())
    return {
        name: np.array(supervisor.GetOutputPort(name).Eval(context))
        for name in (
            "s_p",
            "s_p_terms",
            "reaction_time",
            "stopping_time",
            "v_toward_human",
            "effective_mass",
            "speed_scale",
            "mode",
        )
    }, supervisor


def tables():
    out, supervisor = _outputs()
    m_r = float(out["effective_mass"][0])
    lines = [
        "`python -m closerange.analysis.supervisor_evidence`",
        "",
        "Body regions (ISO/TS 15066:2016 Tables A.2 and A.3) and v_max = "
        "F / sqrt(μ k) for the LWR's forearm (lwr_link_4) at the benchmark "
        f"state, m_R = {m_r:.2f} kg along the direction to the person, "
        "and for an infinitely heavy robot (μ = m_H).",
        "",
        "| region | F quasi-static [N] | F transient [N] | k [N/mm] | "
        "m_H [kg] | v_max forearm [m/s] | v_max m_R = ∞ [m/s] |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in ISO_TS_15066_BODY_REGIONS:
        k = r.spring_constant
        f = r.transient_force
        mu = 1.0 / (1.0 / r.effective_mass + 1.0 / m_r)
        lines.append(
            f"| {r.name} | {r.quasi_static_force:.0f} | {f:.0f} | "
            f"{k / 1e3:.0f} | {r.effective_mass:g} | "
            f"{f / np.sqrt(mu * k):.3f} | "
            f"{f / np.sqrt(r.effective_mass * k):.3f} |"
        )
    names = ("S_h", "S_r", "S_s", "C", "Z_d", "Z_r")
    terms = out["s_p_terms"]
    lines += [
        "",
        "S_p at the benchmark state (default config, two mast cameras as "
        f"sensor frames, measured latency 0.12 s): T_r = "
        f"{out['reaction_time'][0]:.3f} s, T_s = "
        f"{out['stopping_time'][0]:.3f} s, v_r = "
        f"{out['v_toward_human'][0]:.3f} m/s.",
        "",
        "| " + " | ".join(names) + " | S_p |",
        "|" + "---|" * (len(names) + 1),
        "| "
        + " | ".join(f"{x:.3f}" for x in terms)
        + f" | {out['s_p'][0]:.3f} |",
        "",
        f"At 0.6 m the supervisor is in mode "
        f"`{supervisor.mode_names[int(out['mode'][0])]}` with speed scale "
        f"{out['speed_scale'][0]:.3f} (region lower_arm_wrist).",
    ]
    return "\n".join(lines)


def evidence(context):
    """Evidence producer of block ``supervisor_regions``
    (docs/supervisor.md)."""
    return tables()


def main():
    print(tables())


if __name__ == "__main__":
    main()
