"""Published controller: Yin et al.'s pendulum loop. Our region of attraction
(:func:`certify.certify`) against their ellipsoidal quadratic-constraint SDP, the baseline
the paper argues against (section "Stability of Neural Feedback Loops using Sum of
Squares"), and the true region estimated by simulation.

Loop: ``certify.benchmarks.load_controller("yin2021-pendulum")`` (2×32 tanh, u saturated at
±0.7) on ``certify.loops.plants.yin_pendulum()`` (Euler, Δt = 0.02).

(a) **True ROA**: a grid of initial states simulated for 40 s; converged when the final
    state is within 1e-3 of the origin; area = grid cell area × count.
(b) **Quadratic-constraint ellipsoid** (Yin, Seiler & Arcak, IEEE TAC 2022), re-expressed
    in cvxpy: E = {xᵀPx ≤ 1}, local sector constraints [α, 1] on every tanh (first-layer
    pre-activations |v¹| ≤ 0.1, the following bounds by interval propagation), a sector
    [0, 1 − sin(θ̄)/θ̄] on θ − sin θ for |θ| ≤ θ̄ = 0.73, the saturation's local sector,
    E inside {|v¹ᵢ| ≤ 0.1} ∩ {|θ| ≤ θ̄}; minimise trace P. (Their off-by-one IQC is left
    out.)
(c) **Ours**: ``certify.certify(net, plant, task="roa", region=REGION,
    options=CertifyOptions(refine=options))`` (the plain call) on the natural box θ ∈ [−4, 4],
    ω ∈ [−14, 14], which proves the region of attraction by refinement (docs/certify.md,
    "Refinement": the local quadratic V, then a degree-6 V fitted to simulations, the
    decrease proved cell by cell); ``quick=True`` uses
    the smaller :data:`QUICK` options. ``check(10_000)`` simulates samples of the certified
    set.
(d) The former result, in the full run only: one SOS program with a quadratic V in
    coordinates rotated to the first layer (rank ≈ 1: singular values 0.89 and 0.001,
    direction 39.4°; ``Plant.linear_transform``) on the box |y0| ≤ 0.632 (|v¹| ≤ 0.1 for the
    largest weight row, as in (b)) ∩ the slab |θ| ≤ θ̄ of (b), ``expand=3`` (docs/certify.md).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure
from torch import nn

import certify
from certify import plants
from certify.benchmarks import load_controller
from certify.experiments.report import Row, v_degree
from certify.poly.polynomial import Polynomial
from certify.sets.semialgebraic import SemialgebraicSet

BOX = (0.632, 2.0)  # half-widths of the box in the rotated coordinates (y0 along w¹, y1 across)
THETA_BAR = 0.73  # the slab |θ| ≤ θ̄ of the region, as in (b)
EXPAND = 3
REGION = {"theta": (-4.0, 4.0), "omega": (-14.0, 14.0)}
# quick: 4.94 (the IQC ellipsoid 1.750) in 33 s on one core (22 Dec 2026)
QUICK = certify.RefineOptions(grid=16, max_cells=100_000, samples=1500, cegis_rounds=0)
FULL = certify.RefineOptions()  # the defaults: degree-6 V, 400 000 cells, one refit


def true_roa(net: nn.Module, n: int = 201) -> dict:
    """Area of the n × n grid points whose trajectories converge (module docstring, (a))."""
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


def qc_ellipsoid(net: nn.Module, v1_bound: float = 0.1, theta_bound: float = 0.73) -> dict:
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


def refined_roa(net: nn.Module, options: certify.RefineOptions, n_check: int
                ) -> tuple[dict, certify.Certificate]:
    """The plain refinement call on :data:`REGION` (module docstring, (c))."""
    t0, c0 = time.perf_counter(), time.process_time()
    cert = certify.certify(net, plants.yin_pendulum(), task="roa", region=REGION,
                           options=certify.CertifyOptions(refine=options))
    out = {"certified": cert.certified, "reason": cert.reason, "gamma": cert.gamma,
           "area": cert.area, "seconds": time.perf_counter() - t0,
           "cpu_seconds": time.process_time() - c0, "region": REGION,
           "options": repr(options), "timings": cert.timings,
           "cells": (cert.details.get("cells") or {}).get("cells")}
    _check(out, cert, n_check)
    return out, cert


def certified_roa(net: nn.Module, box: tuple[float, float], n_check: int,
                  theta_bar: float = THETA_BAR, expand: int = EXPAND
                  ) -> tuple[dict, certify.Certificate]:
    """One SOS program in rotated coordinates (module docstring, (d))."""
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
    cert = certify.certify(loop_net, plant, task="roa", region=region,
                           options=certify.CertifyOptions(bounds="linear", expand=expand,
                                                          method="single"))
    secs, cpu = time.perf_counter() - t0, time.process_time() - c0
    out = {"certified": cert.certified, "reason": cert.reason, "gamma": cert.gamma,
           "area": cert.area, "seconds": secs, "cpu_seconds": cpu, "box_y": box,
           "theta_bar": theta_bar, "angle_deg": float(np.degrees(angle)), "expand": expand,
           "rotation": rot.tolist(),
           "expand_rounds": cert.details.get("expand_rounds"),
           "timings": cert.timings, "variables": cert.details.get("variables"),
           "gram_blocks": sorted(cert.details.get("blocks", []))[-3:]}
    _check(out, cert, n_check)
    return out, cert


def _check(out: dict, cert: certify.Certificate, n_check: int) -> None:
    """``cert.check(n_check)`` (simulated samples of the certified set) into ``out``."""
    if cert.certified:
        t1 = time.perf_counter()
        bad = cert.check(n_check)
        out.update(check_samples=n_check, check_failures=int(len(bad)),
                   check_seconds=time.perf_counter() - t1, V=str(cert.V))


def _figure(path: Path, cert: certify.Certificate, qc: dict) -> None:
    """Our certified set {V ≤ γ} over simulated trajectories, and the QC ellipsoid."""
    fig = Figure(figsize=(5, 4))
    ax = fig.subplots()
    cert.plot(ax=ax, trajectories=8, label=f"ours, area {cert.area:.3g}")
    if qc.get("P") is not None:
        t = np.linspace(0, 2 * np.pi, 400)
        w, v = np.linalg.eigh(np.asarray(qc["P"]))
        e = v @ np.diag(1 / np.sqrt(w)) @ np.vstack([np.cos(t), np.sin(t)])
        ax.plot(e[0], e[1], color="tab:red", label="QC ellipsoid (Yin et al.)")
    ax.set_xlabel("θ")
    ax.set_ylabel("ω")
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def run(out: Path, quick: bool = False) -> list[Row]:
    """Our certified area beside the QC ellipsoid's, with the simulated ROA and the ratio
    certified / simulated; in the full run a second row, the former single SOS program;
    ``published.png`` and ``published.json``. ``quick``: smaller refinement options, a
    coarser simulation grid and 2 000 checked samples."""
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    net = load_controller("yin2021-pendulum")
    true = true_roa(net, n=61 if quick else 201)
    qc = qc_ellipsoid(net)
    options = QUICK if quick else FULL
    ours, cert = refined_roa(net, options, 2000 if quick else 10_000)
    record = {"true": true, "qc": qc, "ours": ours}
    secs = time.perf_counter() - t0
    what = "Yin et al.'s 2×32 tanh pendulum loop: certified ROA area"
    paper = f"QC ellipsoid {qc['area']:.4g}" if qc.get("area") else "QC ellipsoid: " + \
        str(qc.get("status"))
    rows = []
    if not cert.certified:
        rows.append(Row("published", what, paper, "—", "not certified", secs, None,
                        cert.reason))
    else:
        failures = ours["check_failures"]
        if failures:
            raise RuntimeError(f"check() found {failures} trajectories that leave the "
                               "certified set: a soundness bug, please report it")
        _figure(out / "published.png", cert, qc)
        ratio = cert.area / true["area"]
        ours["ratio_to_simulated"] = ratio
        note = (f"refinement on θ ∈ ±4, ω ∈ ±14: {v_degree(cert, options.lyapunov_degree)}, "
                f"≤ {options.max_cells} cells, {options.cegis_rounds} refits; simulated ROA "
                f"≈ {true['area']:.3g} (grid {true['grid']}²), certified / simulated = "
                f"{ratio:.3f}; check({ours['check_samples']}): {failures} failures")
        if qc.get("area"):
            note += f"; ours / QC = {cert.area / qc['area']:.2f}"
        rows.append(Row("published", what, paper, f"{cert.area:.4g}", "validated", secs,
                        "published.png", note,
                        match_reason="a larger certified set than the baseline's is the "
                        "aim, not the same number"))
    if not quick:
        t1 = time.perf_counter()
        single, c1 = certified_roa(net, BOX, 10_000)
        record["single"] = single
        ok = c1.certified and single.get("check_failures", 1) == 0
        rows.append(Row("published", what + ", one SOS program", paper,
                        f"{c1.area:.4g}" if c1.certified else "—",
                        "validated" if ok else "not certified", time.perf_counter() - t1,
                        None, f"quadratic V, rotated box ∩ slab |θ| ≤ {THETA_BAR}, "
                        f"expand={EXPAND} (method='single')" + ("" if ok else
                                                               f": {c1.reason}")))
    (out / "published.json").write_text(json.dumps(record, indent=1, default=str))
    return rows
