"""How much PUJ's split matters to a control step, on the simulated arm.

The chambers' pressure is a moment that is the same all along a segment, so a small pressure
change adds uniform curvature. This script bends random shapes of the simulated paper arm
(0, 0.2 and 0.5 kg at the tip), steps one bending pressure component of one segment by
2.5 kPa, and predicts the tip's motion from the joints' measured change (bend angles and
`d1 + d2`, the split held, as the controller's step holds it) with three sets of PUJ columns:

- ``joint``: the Jacobian at the measured configuration, bends turned about the joint;
- ``middle``: the same, bends turned about the segment's middle (what the controller uses);
- ``arc``: the Jacobian with the split set to zero (every segment an arc, as PCC sees it).

It prints the median and 90th percentile of the prediction's relative error per load
(README, "The controller on the simulated arm"). About 30 s.

    python examples/split_and_actuation.py
"""

from __future__ import annotations

import numpy as np

import puj
from puj.sim import SoftArmSim


def components(p: np.ndarray) -> tuple[float, float, float]:
    py = ((p[0] + p[2]) - (p[1] + p[3])) / 2
    px = ((p[0] + p[1]) - (p[2] + p[3])) / 2
    return py, px, (p.sum() - 2 * abs(py) - 2 * abs(px)) / 4


def main() -> None:
    cfg = puj.Config.paper_arm()
    sim, arm = SoftArmSim(cfg), puj.Arm(cfg)
    n, p_max = cfg.segments, 2.5e5
    rng = np.random.default_rng(3)
    errors: dict[str, dict[float, list[float]]] = {"joint": {}, "middle": {}, "arc": {}}
    for load in (0.0, 0.2, 0.5):
        for _ in range(12):
            c = rng.uniform(-0.3, 0.3, (n, 2)) * p_max
            p0 = np.array([puj.chambers_from_components(a, b, 0.02 * p_max) for a, b in c])
            f0 = sim.solve_static(p0, tip_mass=load).frames
            q0 = arm.estimate(f0, position_noise_m=0.0)
            seg_q = q0.reshape(n, 4)
            jac = arm.jacobian(q0)
            middle = jac.copy()
            for i in range(n):
                a = f0[i][:3, 2] * 0.5 * (seg_q[i, 0] - seg_q[i, 3])
                for col in (4 * i + 1, 4 * i + 2):
                    middle[:3, col] += np.cross(jac[3:, col], a)
            arcs = seg_q.copy()
            arcs[:, [0, 3]] = ((arcs[:, 0] + arcs[:, 3]) / 2)[:, None]
            columns = {"joint": jac, "middle": middle, "arc": arm.jacobian(arcs.ravel())}
            for seg in range(n):
                for comp in range(2):
                    p1 = p0.copy()
                    py, px, pz = components(p0[seg])
                    step = 0.01 * p_max
                    p1[seg] = puj.chambers_from_components(
                        py + step * (comp == 0), px + step * (comp == 1), pz
                    )
                    f1 = sim.solve_static(p1, tip_mass=load).frames
                    dq = (arm.estimate(f1, position_noise_m=0.0) - q0).reshape(n, 4)
                    total = dq[:, 0] + dq[:, 3]
                    held = np.stack([total / 2, dq[:, 1], dq[:, 2], total / 2], axis=1).ravel()
                    moved = f1[-1][:3, 3] - f0[-1][:3, 3]
                    for name, j in columns.items():
                        e = np.linalg.norm(j[:3] @ held - moved) / np.linalg.norm(moved)
                        errors[name].setdefault(load, []).append(e)
    print("columns  load    median    p90   (error of the predicted tip motion)")
    for name, per_load in errors.items():
        for load, e in per_load.items():
            print(
                f"{name:7s} {load:4.1f} kg  {np.median(e) * 100:5.2f} %  "
                f"{np.percentile(e, 90) * 100:5.2f} %"
            )


if __name__ == "__main__":
    main()
