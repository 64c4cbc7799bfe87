"""Region of attraction of Yin et al.'s published pendulum loop: their ellipsoidal
quadratic-constraint SDP (the baseline the paper argues against) against ours, and the
true region estimated by simulation.

    .venv/bin/python bench/roa_pendulum.py [--quick] [--out bench-results]

Loop: ``certify.benchmarks.load_controller("yin2021-pendulum")`` (2×32 tanh, u saturated at
±0.7) on ``certify.plants.yin_pendulum()`` (Euler, Δt = 0.02).

(a) **True ROA**: a grid of initial states simulated for 40 s; converged when the final
    state is within 1e-3 of the origin; area = grid cell area × count.
(b) **Quadratic-constraint ellipsoid** (Yin, Seiler & Arcak, IEEE TAC 2022), re-expressed
    in cvxpy: E = {xᵀPx ≤ 1}, local sector constraints [α, 1] on every tanh (first-layer
    pre-activations |v¹| ≤ 0.1, the following bounds by interval propagation), a sector
    [0, 1 − sin(θ̄)/θ̄] on θ − sin θ for |θ| ≤ θ̄ = 0.73, the saturation's local sector,
    E inside {|v¹ᵢ| ≤ 0.1} ∩ {|θ| ≤ θ̄}; minimise trace P. (Their off-by-one IQC is left
    out; the issue quotes 1.75 for this re-expression.)
(c) **Ours**: ``certify.certify(..., task="roa", expand=3)`` with a quadratic V. The
    network's first layer has rank ≈ 1 (singular values 0.89 and 0.001; direction 39.4°),
    so the loop is certified in rotated coordinates y = Rᵀz (``Plant.linear_transform``)
    on the region box ∩ {|θ| ≤ θ̄}: a box aligned with the first layer (|y0| ≤ 0.632 is
    |v¹| ≤ 0.1 for the largest weight row, as in (b)) cut by the same slab on θ as (b), so
    that the Taylor enclosure of sin θ is computed for |θ| ≤ θ̄ (``--theta``). The rotation
    keeps areas. ``expand=3``: log-det re-weighting rounds (docs/certify.md).
    ``check(10_000)`` simulates samples of the certified set.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import certify  # noqa: E402
from certify import plants  # noqa: E402
from certify.benchmarks import load_controller  # noqa: E402
from certify.poly import Polynomial  # noqa: E402
from certify.semialgebraic import SemialgebraicSet  # noqa: E402

BOX = (0.632, 2.0)  # half-widths of the box in the rotated coordinates (y0 along w¹, y1 across)
THETA_BAR = 0.73  # the slab |θ| ≤ θ̄ of the region, as in (b)
EXPAND = 3


def true_roa(net: nn.Module, quick: bool) -> dict:
    """Area of the grid points whose trajectories converge."""
    n = 81 if quick else 201
    th = np.linspace(-2 * np.pi, 2 * np.pi, n)
    om = np.linspace(-16, 16, n)
    tt, ww = np.meshgrid(th, om)
    z0 = torch.tensor(np.column_stack([tt.ravel(), ww.ravel()]))
    t0 = time.perf_counter()
    tr = plants.yin_pendulum().simulate(net, z0, 2000)
    ok = (tr[:, -1].abs().max(dim=1).values < 1e-3).numpy()
    cell = (th[1] - th[0]) * (om[1] - om[0])
    edge = ok.reshape(n, n)
    return {"area": float(ok.sum() * cell), "grid": n, "seconds": time.perf_counter() - t0,
            "touches_grid_edge": bool(edge[0].any() or edge[-1].any() or edge[:, 0].any()
                                      or edge[:, -1].any())}


def iqc_ellipsoid(net: nn.Module, v1_bound: float = 0.1, theta_bound: float = 0.73) -> dict:
    """The ellipsoid of the quadratic-constraint SDP (module docstring, (b))."""
    import cvxpy as cp

    w1, w2, w3 = (m.weight.detach().numpy() for m in net if isinstance(m, nn.Linear))
    p = plants.yin_pendulum()
    a, b = p.linearize()  # the Euler step at θ = 0: sin θ = θ − φ with φ = θ − sin θ
    b_phi = np.array([[0.0], [-0.02 * 20.0]])
    n1, n2 = w1.shape[0], w2.shape[0]
    v1 = np.full(n1, v1_bound)
    alpha1 = np.tanh(v1) / v1
    v2 = np.abs(w2) @ np.tanh(v1)
    alpha2 = np.tanh(v2) / v2
    v3 = float((np.abs(w3) @ np.tanh(v2))[0])
    alpha3 = min(1.0, 0.7 / v3)
    beta_phi = 1 - np.sin(theta_bound) / theta_bound
    # ξ = [x (2), w1 (n1), w2 (n2), u (1), φ (1)]
    nx = 2 + n1 + n2 + 2
    ex = np.zeros((2, nx))
    ex[:, :2] = np.eye(2)
    ew1 = np.zeros((n1, nx))
    ew1[:, 2:2 + n1] = np.eye(n1)
    ew2 = np.zeros((n2, nx))
    ew2[:, 2 + n1:2 + n1 + n2] = np.eye(n2)
    eu = np.zeros((1, nx))
    eu[0, -2] = 1
    ephi = np.zeros((1, nx))
    ephi[0, -1] = 1
    pre = [w1 @ ex, w2 @ ew1, w3 @ ew2]
    post = [ew1, ew2, eu]
    alphas = [alpha1, alpha2, np.array([alpha3])]
    nxt = a @ ex + b @ eu + b_phi @ ephi
    P = cp.Variable((2, 2), symmetric=True)
    lams = [cp.Variable(len(al), nonneg=True) for al in alphas]
    mu = cp.Variable(nonneg=True)

    def sector(v, w, al, lam):
        # Σ λ_i (w_i − α_i v_i)(v_i − w_i) as a quadratic form in ξ (≥ 0 on the loop)
        left = w - np.diag(al) @ v
        right = v - w
        m = left.T @ cp.diag(lam) @ right
        return 0.5 * (m + m.T)

    qc = sum(sector(v, w, al, lam) for v, w, al, lam in zip(pre, post, alphas, lams,
                                                             strict=True))
    eth = ex[:1]
    phi_qc = mu * 0.5 * ((ephi).T @ (beta_phi * eth - ephi) + (beta_phi * eth - ephi).T @ ephi)
    m = nxt.T @ P @ nxt - ex.T @ P @ ex + qc + phi_qc
    cons = [P >> 1e-6 * np.eye(2), m << 0]
    for row in w1:
        cons.append(cp.bmat([[np.array([[v1_bound ** 2]]), row.reshape(1, 2)],
                             [row.reshape(2, 1), P]]) >> 0)
    e1 = np.array([[1.0, 0.0]])
    cons.append(cp.bmat([[np.array([[theta_bound ** 2]]), e1], [e1.T, P]]) >> 0)
    prob = cp.Problem(cp.Minimize(cp.trace(P)), cons)
    t0 = time.perf_counter()
    prob.solve(solver=cp.CLARABEL)
    secs = time.perf_counter() - t0
    if prob.status not in ("optimal", "optimal_inaccurate"):
        return {"status": prob.status, "area": None, "seconds": secs}
    pv = P.value
    return {"status": prob.status, "area": float(np.pi / np.sqrt(np.linalg.det(pv))),
            "P": pv.tolist(), "seconds": secs, "alpha_sat": alpha3}


def ours(net: nn.Module, box: tuple[float, float], n_check: int, theta_bar: float = THETA_BAR,
         expand: int = EXPAND) -> tuple[dict, certify.Certificate]:
    """certify(..., task="roa") in rotated coordinates (module docstring, (c))."""
    w1 = next(m for m in net if isinstance(m, nn.Linear)).weight.detach().numpy()
    d = np.linalg.svd(w1)[2][0]  # the first layer's dominant input direction
    angle = float(np.arctan2(d[1], d[0]))
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    plant = plants.yin_pendulum().linear_transform(rot)
    lin = nn.Linear(2, 2, bias=False, dtype=torch.float64)
    with torch.no_grad():
        lin.weight.copy_(torch.tensor(rot))
    loop_net = nn.Sequential(lin, *net)
    y0, y1 = Polynomial.variable("y0"), Polynomial.variable("y1")
    theta = y0 * float(rot[0, 0]) + y1 * float(rot[0, 1])  # θ = (R y)_0
    region = SemialgebraicSet(("y0", "y1"), [], [theta * -1.0 + theta_bar, theta + theta_bar],
                              {"y0": (-box[0], box[0]), "y1": (-box[1], box[1])},
                              inequality_labels=["θ ≤ θ̄", "−θ ≤ θ̄"])
    t0, c0 = time.perf_counter(), time.process_time()
    cert = certify.certify(loop_net, plant, task="roa", region=region, bounds="linear",
                           expand=expand)
    secs, cpu = time.perf_counter() - t0, time.process_time() - c0
    out = {"certified": cert.certified, "reason": cert.reason, "gamma": cert.gamma,
           "area": cert.area, "seconds": secs, "cpu_seconds": cpu, "box_y": box,
           "theta_bar": theta_bar, "angle_deg": float(np.degrees(angle)), "expand": expand,
           "expand_rounds": cert.details.get("expand_rounds"),
           "timings": cert.timings, "variables": cert.details.get("variables"),
           "gram_blocks": sorted(cert.details.get("blocks", []))[-3:]}
    if cert.certified:
        t1 = time.perf_counter()
        bad = cert.check(n_check)
        out.update(check_samples=n_check, check_failures=int(len(bad)),
                   check_seconds=time.perf_counter() - t1, V=str(cert.V))
    return out, cert


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="coarser grid, fewer checks")
    parser.add_argument("--out", type=Path, default=None, help="write results.json and a plot")
    parser.add_argument("--box", type=float, nargs=2, default=BOX)
    parser.add_argument("--theta", type=float, default=THETA_BAR, help="the slab |θ| ≤ θ̄")
    parser.add_argument("--expand", type=int, default=EXPAND)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    net = load_controller("yin2021-pendulum")
    res = {"machine": "shared 2-core machine (timings indicative)",
           "load": os.getloadavg()}
    res["true"] = true_roa(net, args.quick)
    print(f"true ROA (grid {res['true']['grid']}²): area {res['true']['area']:.3g}")
    res["iqc"] = iqc_ellipsoid(net)
    print(f"IQC ellipsoid: area {res['iqc']['area']} ({res['iqc']['status']}, "
          f"{res['iqc']['seconds']:.2f} s)")
    res["ours"], cert = ours(net, tuple(args.box), 2000 if args.quick else 10_000,
                             args.theta, args.expand)
    o = res["ours"]
    print(f"ours: certified={o['certified']} area {o['area']} ({o['seconds']:.1f} s wall, "
          f"{o['cpu_seconds']:.1f} s CPU; {o['expand_rounds']} expand rounds kept): "
          f"{o['reason']}")
    if o["certified"]:
        print(f"check({o['check_samples']}): {o['check_failures']} failures")
    if o["area"] and res["iqc"]["area"]:
        res["ratio_ours_to_iqc"] = o["area"] / res["iqc"]["area"]
        print(f"certified area: ours {o['area']:.4f}, IQC ellipsoid {res['iqc']['area']:.4f}; "
              f"ratio ours / IQC = {res['ratio_ours_to_iqc']:.3f}; "
              f"ours / true = {o['area'] / res['true']['area']:.3f}")
    print(json.dumps({k: v for k, v in res.items()}, default=str))
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "roa_pendulum.json").write_text(json.dumps(res, indent=1, default=str))


if __name__ == "__main__":
    main()
