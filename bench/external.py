"""Published controllers through the plain call (``--loops``: ``pendulum``, ``cartpole``,
``pvtol``; default all three). The Yang et al. (ICML 2024) pendulum
(``certify.benchmarks.load_published("yang2024-pendulum")``, their weights), certified by
``certify.certify(model, plant, task="roa", region=box)`` with no options, beside their own
verified set {V_nn ≤ 672} ∩ box (Monte Carlo area of their V) and the simulated true region
of attraction in the box; every number an independent numpy loop of their Euler map
computes (not the library's simulator), and samples of the certified set checked to converge
in it; then their own V re-verified on their loop by ``RefineOptions(candidate=V)``
(``max_depth=32``, ``max_cells=1_500_000``) and the proof re-checked (``verify``). Table:
docs/certify.md, "Published controllers".

The 4-state cart-pole of the earlier method's baseline (``load_published("nlc-cartpole")``,
[−1, 1]⁴, their set {V_nn ≤ 4.915}) and the 6-state planar quadrotor of Yang et al.
(``load_published("yang2024-pvtol")``, [−1, 1]⁶, their ellipsoid {V ≤ 0.644104}) go the
same way: the plain call, their volume (by Monte Carlo; for the PVTOL's quadratic V the
exact volume of their whole ellipsoid, an upper bound of their set ∩ box) and the simulated
true one by Monte Carlo, each
loop's Euler map written out here in numpy (their classes' arithmetic, not the library's
plant), 3000 steps, converged when every state is within 1e-6 of the origin and the box was
never left; 2000 samples of our set through the same map. For the PVTOL, their quadratic V
is also given as ``RefineOptions(candidate=V)`` (the local certificate on the controller's
affine piece proves its level), re-checked by ``verify()`` and its samples simulated
(docs/certify.md, "Published controllers").

    OMP_NUM_THREADS=1 .venv/bin/python bench/external.py [--loops pendulum,cartpole,pvtol]
        [--samples 200000] [--check 2000]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import resource
import time

import numpy as np
import torch

import certify
from certify.benchmarks import Quadratic, load_published
from certify.roa.refine import RefineOptions, refined_roa


def _their_map(z: np.ndarray, net: torch.nn.Module, steps: int) -> np.ndarray:
    """Their loop, written out: u = clamp(π(z), ±6), θ⁺ = θ + Δt θ̇,
    θ̇⁺ = θ̇ + Δt((−β/ml²) θ̇ + (g/l) sin θ + u/ml²); the box is left → NaN."""
    m, ln, beta, g, dt = 0.15, 0.5, 0.1, 9.81, 0.05
    ml2 = m * ln * ln
    z = z.copy()
    for _ in range(steps):
        with torch.no_grad():
            u = np.clip(net(torch.from_numpy(z)).numpy()[:, 0], -6.0, 6.0)
        acc = (-beta / ml2) * z[:, 1] + (g / ln) * np.sin(z[:, 0]) + u / ml2
        z = np.stack([z[:, 0] + dt * z[:, 1], z[:, 1] + dt * acc], 1)
        z[np.abs(z).max(axis=1) > 12.0] = np.nan
    return z


def _converged(z: np.ndarray, net: torch.nn.Module, steps: int = 2000) -> np.ndarray:
    end = _their_map(z, net, steps)
    return np.nan_to_num(np.abs(end).max(axis=1), nan=np.inf) < 1e-6


def _cartpole_step(z: np.ndarray, net: torch.nn.Module) -> np.ndarray:
    """baselines/nlc_discrete/cartpole.py: F = clamp(K z, ±30), explicit Euler Δt 0.05."""
    g, mc, mp, ln, dt = 9.8, 1.0, 0.1, 1.0, 0.05
    with torch.no_grad():
        F = np.clip(net(torch.from_numpy(z)).numpy()[:, 0], -30.0, 30.0)
    x, xd, th, thd = z.T
    s, c = np.sin(th), np.cos(th)
    den = mc + mp * s**2
    xdd = (F + mp * s * (ln * thd**2 - g * c)) / den
    thdd = (-F * c - mp * ln * thd**2 * c * s + (mc + mp) * g * s) / (ln * den)
    return np.stack([x + dt * xd, xd + dt * xdd, th + dt * thd, thd + dt * thdd], 1)


def _pvtol_step(z: np.ndarray, net: torch.nn.Module) -> np.ndarray:
    """Their PvtolDynamics (m 4, I 0.0475, arm 0.25, g 9.8, Δt 0.05) under the thrusts
    T = clamp(net(x) − net(0) + m g/2, 0, 39.2) (``net`` is net(x) − net(0))."""
    m, inertia, g, arm, dt = 4.0, 0.0475, 9.8, 0.25, 0.05
    with torch.no_grad():
        T = np.clip(net(torch.from_numpy(z)).numpy() + m * g / 2, 0.0, 39.2)
    x, y, th, xd, yd, thd = z.T
    c, s = np.cos(th), np.sin(th)
    return np.stack([x + dt * (xd * c - yd * s), y + dt * (xd * s + yd * c), th + dt * thd,
                     xd + dt * (yd * thd - g * s),
                     yd + dt * (-xd * thd - g * c + (T[:, 0] + T[:, 1]) / m),
                     thd + dt * (T[:, 0] - T[:, 1]) * arm / inertia], 1)


def _settles(step, z: np.ndarray, net: torch.nn.Module, steps: int = 3000) -> np.ndarray:
    """Which states of ``z`` converge (within 1e-6) under ``step`` without leaving [−1, 1]ⁿ."""
    z = z.copy()
    for _ in range(steps):
        z = step(z, net)
        z[np.abs(z).max(axis=1) > 1.0] = np.nan
    return np.nan_to_num(np.abs(z).max(axis=1), nan=np.inf) < 1e-6


def _plain_call(pub):
    """The plain call ``certify.certify(model, plant, task="roa", region=box)`` on a
    published loop: the certificate, its wall and CPU seconds."""
    t0, c0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_SELF).ru_utime
    cert = certify.certify(pub.model, pub.plant, task="roa", region=pub.box)
    return (cert, time.perf_counter() - t0,
            resource.getrusage(resource.RUSAGE_SELF).ru_utime - c0)


def _box_row(name: str, label: str, step, theirs_label: str, args) -> bool:
    """One row: the plain call on ``name``, their volume, the simulated truth, our claims
    checked by the numpy map ``step``; True when ours ≥ theirs and every sample converges."""
    pub = load_published(name)
    n = pub.plant.n_states
    full = 2.0 ** n
    z = np.random.default_rng(0).uniform(-1, 1, (args.samples, n))
    with torch.no_grad():
        theirs = full * float(np.mean(pub.lyapunov(torch.from_numpy(z)).numpy()[:, 0]
                                      <= pub.level))
    if isinstance(pub.lyapunov, Quadratic):  # their whole ellipsoid: ≥ their set ∩ box, exact
        M = pub.lyapunov.M.numpy()
        theirs = float(np.pi ** (n / 2) / math.gamma(n / 2 + 1) * pub.level ** (n / 2)
                       / np.sqrt(np.linalg.det(M)))
    t0 = time.perf_counter()
    truth = full * float(np.mean(_settles(step, z[:50_000], pub.model)))
    t_truth = time.perf_counter() - t0
    verdict = True
    if name == "yang2024-pvtol":  # first: the plain call runs long in six states
        verdict = _their_quadratic(pub, step, theirs, args)
    cert, wall, cpu = _plain_call(pub)
    print(f"\n{label}: certified {cert.certified}: {cert.reason}")
    ours = cert.volume if cert.certified else 0.0
    ok = int(_settles(step, cert.sample(args.check, seed=3), pub.model).sum()) \
        if cert.certified else None
    t0 = time.perf_counter()
    checked = bool(cert.certified and cert.verify())
    print(f"verify() of the plain call's proof: {checked} in {time.perf_counter() - t0:.0f} s")
    print(f"| loop | ours (plain call) | theirs {theirs_label} | simulated true | ours / true "
          "| wall s | CPU s | certified samples converging |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    print(f"| {label} | {ours:.4g} | {theirs:.4g} | {truth:.4g} | {ours / truth:.1%} | "
          f"{wall:.0f} | {cpu:.0f} | {'—' if ok is None else f'{ok}/{args.check}'} |")
    print(f"(true: 50 000 samples, 3000 steps, {t_truth:.0f} s; theirs: {args.samples} "
          "samples; rounds:", {k: (v.get("candidate"), v.get("gamma"), v.get("area"))
                               for k, v in cert.details.items() if k.startswith("round")},
          "timings:", {k: round(v, 1) for k, v in cert.timings.items()}, ")")
    return verdict and bool(checked and ours >= theirs and ok == args.check)


def _their_quadratic(pub, step, theirs: float, args) -> bool:
    """Their quadratic V as ``RefineOptions(candidate=V)``: the level the local certificate
    on the controller's affine piece proves, ``verify()``, and samples through ``step``."""
    states = tuple(pub.plant.states)
    t0 = time.perf_counter()
    cert = refined_roa(pub.model, pub.plant, pub.box,
                       RefineOptions(candidate=pub.lyapunov.polynomial(states)))
    wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    checked = cert.certified and cert.verify()
    t_verify = time.perf_counter() - t0
    ok = int(_settles(step, cert.sample(args.check, seed=4), pub.model).sum()) \
        if cert.certified else None
    ours = cert.volume if cert.certified else 0.0
    print(f"their V through candidate=: certified {cert.certified}, γ = {cert.gamma} (their "
          f"level {pub.level}), volume {ours:.6g} (their whole ellipsoid {theirs:.6g}), "
          f"{wall:.0f} s, local certificate {cert.details.get('local')}; verify() {checked} "
          f"in {t_verify:.0f} s; samples converging {ok}/{args.check}")
    return bool(checked and ok == args.check)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loops", default="pendulum,cartpole,pvtol")
    ap.add_argument("--samples", type=int, default=200_000)
    ap.add_argument("--check", type=int, default=2000)
    args = ap.parse_args()
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, OMP_NUM_THREADS="
          f"{os.environ.get('OMP_NUM_THREADS')}, {platform.processor() or platform.machine()}")
    loops = args.loops.split(",")
    verdicts = {}
    if "cartpole" in loops:
        verdicts["cart-pole"] = _box_row("nlc-cartpole", "NLC cart-pole, [−1, 1]⁴",
                                         _cartpole_step, "{V_nn ≤ 4.915}", args)
    if "pvtol" in loops:
        verdicts["PVTOL"] = _box_row("yang2024-pvtol", "Yang et al. PVTOL, [−1, 1]⁶",
                                     _pvtol_step, "{V ≤ 0.644104}", args)
    for k, v in verdicts.items():
        print(f"{'PASS' if v else 'MISS'}: {k} (ours ≥ theirs, every certified sample "
              "converging)")
    if "pendulum" in loops:
        _pendulum(args)


def _pendulum(args) -> None:
    pub = load_published("yang2024-pendulum")
    lo = np.array([b[0] for b in pub.box.values()])
    hi = np.array([b[1] for b in pub.box.values()])
    full = float(np.prod(hi - lo))
    z = np.random.default_rng(0).uniform(lo, hi, (args.samples, 2))
    with torch.no_grad():
        theirs = full * float(np.mean(pub.lyapunov(torch.from_numpy(z)).numpy()[:, 0]
                                      <= pub.level))
    t0 = time.perf_counter()
    truth = full * float(np.mean(_converged(z[:50_000], pub.model)))
    t_truth = time.perf_counter() - t0

    cert, wall, cpu = _plain_call(pub)
    print(f"certified: {cert.certified} ({cert.details.get('method')}): {cert.reason}")
    ok = None
    if cert.certified:
        s = cert.sample(args.check, seed=3)
        ok = int(_converged(s, pub.model).sum())
    area = cert.area if cert.certified else 0.0
    print()
    print("| loop | ours (plain call) | theirs {V_nn ≤ 672} ∩ box | simulated true | "
          "ours / true | wall s | CPU s | certified samples converging |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    print(f"| Yang et al. pendulum, [−12, 12]² | {area:.1f} | {theirs:.1f} | {truth:.1f} | "
          f"{area / truth:.0%} | {wall:.0f} | {cpu:.0f} | "
          f"{'—' if ok is None else f'{ok}/{args.check}'} |")
    print(f"\n(true region: 50 000 of the samples through their map, 2000 steps, "
          f"{t_truth:.0f} s; their area and ours: {args.samples} samples)")
    print("rounds:", {k: v.get("area") for k, v in cert.details.items()
                      if k.startswith("round")}, "timings:",
          {k: round(v, 1) for k, v in cert.timings.items()})
    t0 = time.perf_counter()
    opts = RefineOptions(candidate=pub.lyapunov, max_depth=32, max_cells=1_500_000)
    again = refined_roa(pub.model, pub.plant, pub.box, opts)
    t_again = time.perf_counter() - t0
    t0 = time.perf_counter()
    checked = again.certified and again.verify()
    t_verify = time.perf_counter() - t0
    ok2 = int(_converged(again.sample(args.check, seed=4), pub.model).sum()) \
        if again.certified else None
    print(f"\ntheir V through candidate=: certified {again.certified}, γ = {again.gamma} "
          f"(their level {pub.level}), area {again.area}, {t_again:.0f} s, "
          f"cells {again.details.get('round 0', {}).get('cells')}; verify() {checked} in "
          f"{t_verify:.0f} s; samples converging {ok2}/{args.check}")
    verdict = cert.certified and area >= theirs and ok == args.check
    verdict &= bool(again.certified and again.gamma >= pub.level and checked
                    and ok2 == args.check)
    print(f"{'PASS' if verdict else 'MISS'}: certified area {area:.1f} vs their {theirs:.1f} "
          f"(goal ≥ their area, aim ≥ 400), all certified samples converge: {ok == args.check}; "
          f"their V re-verified with γ ≥ {pub.level}: "
          f"{bool(again.gamma and again.gamma >= pub.level)}")


if __name__ == "__main__":
    main()
