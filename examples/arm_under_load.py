"""The simulated paper arm with the same pressures and growing tip loads, and the fitted PUJ and
PCC models of the loaded arm (the README's picture).

Run: python examples/arm_under_load.py [OUT.png]
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import puj
from puj.plots import arm_3d
from puj.sim import SoftArmSim


def main(out: Path) -> None:
    cfg = puj.Config.paper_arm()
    sim = SoftArmSim(cfg)
    # Every segment bent towards +x by its first chamber column at 1 bar.
    p = np.zeros((4, 4))
    p[:, 0] = p[:, 2] = 1.0e5
    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    for mass, color in ((0.0, "tab:gray"), (0.5, "tab:blue"), (1.0, "tab:red")):
        state = sim.solve_static(p, tip_mass=mass)
        arm_3d(state, ax=ax, color=color, label=f"{mass * 1e3:.0f} g at the tip", axis_length=0.03)
    ax.set_title("Same pressures, growing tip load")
    ax.legend(fontsize=8)

    # The models fitted to the 1 kg arm, drawn in the bending plane (x–z).
    state = sim.solve_static(p, tip_mass=1.0)
    ax2 = fig.add_subplot(1, 2, 2)
    c = state.centerline
    ax2.plot(c[:, 0], c[:, 2], color="tab:red", lw=5, alpha=0.35, label="simulated rod (1 kg)")
    arm = puj.Arm(cfg)
    frames = arm.forward(arm.estimate(state.frames))
    joints = [frames[0][:3, 3]]
    q = arm.estimate(state.frames)
    for i in range(4):
        f = frames[i]
        joints.append(f[:3, 3] + q[4 * i] * f[:3, 2])  # the universal joint of segment i
        joints.append(frames[i + 1][:3, 3])
    j = np.array(joints)
    ax2.plot(j[:, 0], j[:, 2], "o-", color="tab:blue", ms=4, lw=1.5, label="PUJ (fitted)")
    pcc = puj.PccArm(cfg)
    cc = pcc.estimate(state.frames)
    pts = [np.zeros(3)]
    base = np.eye(4)
    for i in range(4):
        phi, psi, length = cc[3 * i : 3 * i + 3]
        for s in np.linspace(0, 1, 20)[1:]:
            pts.append((base @ puj.pcc.transform(phi, psi, s * length))[:3, 3])
        base = base @ puj.pcc.transform(phi, psi, length)
    pts = np.array(pts)
    ax2.plot(pts[:, 0], pts[:, 2], "--", color="tab:orange", lw=1.5, label="PCC (fitted)")
    ax2.plot(*frames[-1][[0, 2], 3], "s", color="tab:blue", ms=7)
    ax2.plot(base[0, 3], base[2, 3], "s", color="tab:orange", ms=7)
    ax2.invert_yaxis()
    ax2.set_aspect("equal")
    ax2.set_xlabel("x (m)")
    ax2.set_ylabel("z (m, down)")
    e_puj = np.linalg.norm(frames[-1][:3, 3] - state.frames[-1][:3, 3])
    e_pcc = np.linalg.norm(base[:3, 3] - state.frames[-1][:3, 3])
    ax2.set_title(f"Fitted models, tip error PUJ {e_puj:.0e} m, PCC {e_pcc * 1e3:.1f} mm")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}: PUJ tip error {e_puj:.2e} m, PCC {e_pcc * 1e3:.2f} mm")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("arm_under_load.png"))
