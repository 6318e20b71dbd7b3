"""A first tour of puj on the paper's four-segment arm: forward kinematics, estimation of the
configuration from frames (as a motion-capture system would give them), and the Jacobian.

Run: python examples/quickstart.py
"""

from pathlib import Path

import numpy as np

import puj

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "paper_arm.toml"


def show(title: str, a: np.ndarray) -> None:
    print(f"\n{title}")
    print(np.array2string(a, precision=4, suppress_small=True, max_line_width=110))


def main() -> None:
    config = puj.Config.load(CONFIG)
    arm = puj.Arm(config)
    print(f"{arm}: {arm.dof} DoF, segment lengths {arm.segment_lengths.tolist()} m")

    # Each segment (d1, θ1, θ2, d2): unequal d1, d2 is a non-constant-curvature bend.
    q = np.array(
        [
            0.070,
            0.30,
            -0.10,
            0.080,
            0.075,
            0.25,
            0.20,
            0.075,
            0.060,
            -0.40,
            0.35,
            0.090,
            0.080,
            0.15,
            -0.30,
            0.070,
        ]
    )
    frames = arm.forward(q)
    show("Tip pose T_0^4 (m):", frames[-1])

    # The frames as a motion-capture system sees them: in its own world frame, with noise.
    rng = np.random.default_rng(1)
    world = puj.segment_transform([0.3, 0.2, -0.1, 0.5])
    measured = world @ frames
    measured[:, :3, 3] += rng.normal(scale=0.2e-3, size=(5, 3))  # 0.2 mm marker noise
    q_hat, diag = arm.estimate(measured, return_diagnostics=True)
    show("Estimated q (robust estimator):", q_hat.reshape(4, 4))
    print(f"max |q̂ − q| = {np.abs(q_hat - q).max():.2e}")
    print(
        "per-segment position residual (mm):",
        np.array2string(diag["position_residual_m"] * 1e3, precision=3),
    )
    print(
        "per-segment twist about the tip axis (deg):",
        np.array2string(np.degrees(diag["twist_rad"]), precision=4),
    )

    j = arm.jacobian(q)
    show("Jacobian, first segment's columns (rows vx vy vz ωx ωy ωz):", j[:, :4])
    step = arm.jacobian_pinv(q) @ np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.0])
    print(
        f"\nJoint step for a 1 cm tip move along x: |Δq| = {np.linalg.norm(step):.4f}; "
        f"predicted tip move {np.round(j[:3] @ step * 1e3, 3)} mm"
    )

    # The comparison model: a PCC arc and its PUJ equivalent (Lemma 2.1).
    phi, psi, length = 0.9, 1.0, 0.15
    t_pcc = puj.pcc.transform(phi, psi, length)
    for p in ("paper", "torsion_free"):
        t_puj = puj.segment_transform(puj.pcc.to_puj(phi, psi, length, p), p)
        m = t_puj[:3, :3].T @ t_pcc[:3, :3]
        twist = np.degrees(np.arctan2(m[1, 0], m[0, 0]))
        print(
            f"PCC arc (φ={phi}, ψ={psi}) as PUJ '{p}': position error "
            f"{np.linalg.norm(t_puj[:3, 3] - t_pcc[:3, 3]):.1e} m, twist {twist:.2f}°"
        )


if __name__ == "__main__":
    main()
