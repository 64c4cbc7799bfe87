"""Why a closed-loop certificate was refused, and what to try next.

:func:`diagnose` reads a refused :class:`~certify.roa.certificate.Certificate` and says
which condition of the programs of :func:`certify.certify` failed, a state where it fails,
and the next thing to try. Which condition: program 1 asks for a V with V − (z_i/h_i)² SOS
(positivity and {V ≤ 1} ⊆ box) and −ΔV − ε‖z‖² nonnegative on the box (the decrease,
Prop. nflstability). Scaling V by c ≥ 1 keeps the first and only strengthens the second,
so when program 1 is infeasible it is the *decrease* that no V of the degree satisfies;
the *level set* program (eq. (sosroa)) and the *rounding* charge come after it.

Where it fails is found by the true closed loop (float64 simulation, not a proof):

1. trajectories from a sample of the box ∩ region that do not reach the equilibrium (no
   V can decrease along a trajectory that stays in the box without converging, nor at a
   second equilibrium);
2. otherwise the quadratic V of the linearisation (AᵀPA − P = −I, or AᵀP + PA = −I in
   continuous time) at the sampled states: a state where even it does not decrease, or
   an unstable linearisation.

The suggested smaller region is the box shrunk about the equilibrium until it holds no
failing sample. These are hints: only a validated certificate proves anything.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

__all__ = ["Diagnosis", "diagnose"]

SAMPLES = 2000
SHRINK = 0.9  # the suggested region: this fraction of the largest failure-free scaling


@dataclass
class Diagnosis:
    """``constraint``: "decrease", "level set", "rounding" or "setup" (the loop was refused
    before any program); ``counterexample``: a user state where it fails (or None);
    ``evidence``: how that state was found; ``suggestions``: calls to try next, best
    first; ``region``: the suggested smaller box, if any."""

    constraint: str
    explanation: str
    counterexample: np.ndarray | None = None
    evidence: str = ""
    suggestions: list[str] = field(default_factory=list)
    region: dict[str, tuple[float, float]] | None = None

    def __str__(self) -> str:
        lines = [f"failed: {self.constraint} — {self.explanation}"]
        if self.counterexample is not None:
            z = ", ".join(f"{v:.4g}" for v in self.counterexample)
            lines.append(f"counterexample: z = ({z}) — {self.evidence}")
        lines += [f"try: {s}" for s in self.suggestions]
        return "\n".join(lines)


def diagnose(cert: Any, n: int = SAMPLES, seed: int = 0) -> Diagnosis:
    """The :class:`Diagnosis` of the refused certificate ``cert`` (module docstring)."""
    if cert.certified:
        raise ValueError("the certificate holds; there is nothing to diagnose")
    plant, box = cert.plant, cert.box
    if "lyapunov" not in cert.solutions:
        return Diagnosis("setup", cert.reason, suggestions=_setup_hints(cert))
    sol = cert.solutions["lyapunov"]
    if sol.validated and "level_set" in cert.solutions:
        return Diagnosis("level set", "V decreases on the box, but no level set {V ≤ γ} "
                         "was proved inside the region's inequalities (eq. (sosroa))",
                         suggestions=["drop or loosen the region's inequalities, or use "
                                      "task='stability' (V decreases on the whole box)"])
    if sol.validated:
        return Diagnosis("rounding", cert.reason, suggestions=[
            "give the plant float64 coefficients, or a larger epsilon= (a wider margin)"])
    z0 = _sample(cert, n, seed)
    zs = np.array([plant.equilibrium[s] for s in plant.states])
    lo, hi = (np.array([box[s][i] for s in plant.states]) for i in (0, 1))
    diag = _by_simulation(cert, z0, zs, lo, hi)
    if diag is None:
        diag = _by_linearisation(cert, z0, zs)
    bad = diag.pop("bad", None)
    region = None
    if bad is not None and len(bad):
        region = _shrunk(bad, zs, lo, hi, plant.states)
    d = Diagnosis("decrease", diag["explanation"], diag.get("state"), diag.get("evidence", ""),
                  region=region)
    d.suggestions = _hints(cert, region, found=bad is not None and len(bad) > 0)
    return d


def _sample(cert: Any, n: int, seed: int) -> np.ndarray:
    """``n`` uniform states of the box ∩ region, the box's corners and face centres first."""
    states = cert.plant.states
    lo = np.array([cert.box[s][0] for s in states])
    hi = np.array([cert.box[s][1] for s in states])
    k = len(states)
    corners = lo + (hi - lo) * np.array(np.meshgrid(*[[0, 1]] * k)).reshape(k, -1).T \
        if k <= 6 else np.empty((0, k))
    z = np.vstack([corners, np.random.default_rng(seed).uniform(lo, hi, (n, k))])
    if cert.region is not None:
        for g in cert.region.inequalities:
            if g.vars:
                cols = {v: z[:, states.index(v)] for v in g.vars}
                z = z[np.asarray(g.evaluate(cols), dtype=float) >= 0]
    return z


def _steps(plant: Any) -> tuple[int, float | None]:
    if plant.time == "discrete":
        return 400, None
    dt = float(plant.dt) if plant.dt is not None else 0.01
    return int(round(20.0 / dt)), dt


def _by_simulation(cert: Any, z0: np.ndarray, zs: np.ndarray, lo: np.ndarray,
                   hi: np.ndarray) -> dict[str, Any] | None:
    """The first sampled state whose trajectory does not reach the equilibrium."""
    steps, dt = _steps(cert.plant)
    tr = cert.plant.simulate(cert.controller, torch.as_tensor(z0), steps, dt=dt).numpy()
    finite = np.isfinite(tr).all(axis=(1, 2))
    end = np.where(finite, np.abs(np.nan_to_num(tr[:, -1]) - zs).max(axis=1), np.inf)
    bad = ~(end < 1e-3)
    if not bad.any():
        return None
    i = int(np.argmin(np.where(bad, np.abs(z0 - zs).max(axis=1), np.inf)))
    out = (tr[i] < lo) | (tr[i] > hi)
    if out.any(axis=1).any():
        k = int(np.argmax(out.any(axis=1)))
        where = f"its trajectory leaves the box at step {k}, at ({_fmt(tr[i, k])})"
    else:
        where = f"its trajectory stays in the box but ends at ({_fmt(tr[i, -1])})"
    return {"state": z0[i], "bad": z0[bad],
            "explanation": f"{int(bad.sum())} of {len(z0)} sampled states of the box do not "
                           "reach the equilibrium, so no V decreases on the whole box",
            "evidence": f"simulated {steps} steps: {where}"}


def _closed_loop(cert: Any) -> tuple[Any, str]:
    """z ↦ F(z) (discrete) or z ↦ f(z, π(z)) (continuous, by a tiny RK4 step), numpy."""
    plant = cert.plant
    if plant.time == "discrete":
        return (lambda z: plant.simulate(cert.controller, torch.as_tensor(z), 1)
                .numpy()[:, 1]), "discrete"
    h = 1e-5
    return (lambda z: (plant.simulate(cert.controller, torch.as_tensor(z), 1, dt=h)
                       .numpy()[:, 1] - z) / h), "continuous"


def _by_linearisation(cert: Any, z0: np.ndarray, zs: np.ndarray) -> dict[str, Any]:
    """The quadratic V of the linearisation at the sampled states (module docstring)."""
    from scipy import linalg

    F, time = _closed_loop(cert)
    k, eps = len(zs), 1e-6
    A = np.column_stack([(F(zs + eps * e) - F(zs - eps * e))[0] / (2 * eps)
                         for e in np.eye(k)[:, None, :]])
    eig = np.linalg.eigvals(A)
    unstable = np.abs(eig).max() >= 1 if time == "discrete" else eig.real.max() >= 0
    if unstable:
        vec = np.real(np.linalg.eig(A)[1][:, int(np.argmax(
            np.abs(eig) if time == "discrete" else eig.real))])
        return {"state": zs + 1e-2 * vec / np.abs(vec).max(),
                "explanation": "the closed loop's linearisation at the equilibrium is "
                               f"unstable (eigenvalues {np.round(eig, 4).tolist()}): no "
                               "Lyapunov function exists",
                "evidence": "along its unstable eigenvector"}
    P = linalg.solve_discrete_lyapunov(A.T, np.eye(k)) if time == "discrete" else \
        linalg.solve_continuous_lyapunov(A.T, -np.eye(k))
    d = z0 - zs
    if time == "discrete":
        dn = F(z0) - zs
        dV = np.einsum("ni,ij,nj->n", dn, P, dn) - np.einsum("ni,ij,nj->n", d, P, d)
    else:
        dV = 2 * np.einsum("ni,ij,nj->n", d, P, F(z0))
    far = np.abs(d).max(axis=1) > 1e-9
    bad = (dV >= 0) & far
    if not bad.any():
        rel = np.where(far, dV / np.maximum(np.einsum("ni,ni->n", d, d), 1e-300), -np.inf)
        i = int(np.argmax(rel))
        return {"state": z0[i],
                "explanation": "no sampled state violates the decrease of the "
                               "linearisation's quadratic V, so the relaxation is too weak "
                               "here (the Psatz degree, or the network's interval bounds)",
                "evidence": f"the tightest sampled state: there the linearisation's V "
                            f"decreases least, ΔV/‖z − z*‖² = {rel[i]:+.3g}"}
    i = int(np.argmin(np.where(bad, np.abs(d).max(axis=1), np.inf)))
    return {"state": z0[i], "bad": z0[bad],
            "explanation": f"even the linearisation's quadratic V does not decrease at "
                           f"{int(bad.sum())} of {len(z0)} sampled states of the box",
            "evidence": f"ΔV = {dV[i]:+.3g} there for V = (z − z*)ᵀP(z − z*) of the "
                        "linearisation (the simulated loop)"}


def _shrunk(bad: np.ndarray, zs: np.ndarray, lo: np.ndarray, hi: np.ndarray,
            states: tuple[str, ...]) -> dict[str, tuple[float, float]] | None:
    """The box scaled about z* by SHRINK × the largest factor that excludes every failing
    sample (in the norm of the box's half-widths on each side)."""
    d = bad - zs
    width = np.where(d >= 0, hi - zs, zs - lo)
    s = SHRINK * float(np.min(np.max(np.abs(d) / width, axis=1)))
    if not s > 1e-3:
        return None
    return {v: (float(zs[j] - s * (zs[j] - lo[j])), float(zs[j] + s * (hi[j] - zs[j])))
            for j, v in enumerate(states)}


def _hints(cert: Any, region: dict | None, found: bool) -> list[str]:
    opts = cert.details.get("options")
    opts = {} if opts is None else (opts if isinstance(opts, dict) else vars(opts))
    out = []
    if region is not None:
        box = ", ".join(f"{v!r}: ({lo:.3g}, {hi:.3g})" for v, (lo, hi) in region.items())
        out.append(f"a smaller region, region={{{box}}} (no failing sample inside)")
    else:
        zs = cert.plant.equilibrium
        box = ", ".join(f"{v!r}: ({zs[v] + 0.75 * (lo - zs[v]):.3g}, "
                        f"{zs[v] + 0.75 * (hi - zs[v]):.3g})" for v, (lo, hi) in cert.box.items())
        out.append(f"a smaller region, e.g. region={{{box}}}")
    degree = opts.get("lyapunov_degree", cert.V.degree if cert.V is not None else 2)
    if not found or degree == 2:
        out.append("a higher degree: lyapunov_degree=4 with network_degree=2 (a quartic V "
                   "whose network constraints keep constant multipliers)")
    if opts.get("bounds", "interval") == "interval":
        out.append("tighter neuron bounds: bounds='linear'")
    if cert.plant.time == "continuous":
        out.append("certify the sampled-data loop instead: plant.euler(dt) with a small dt")
    return out


def _setup_hints(cert: Any) -> list[str]:
    r = cert.reason
    if "disturbances" in r:
        return ["certify.reach(model, plant, ...) bounds the states under disturbances"]
    if "marginally stable" in r:
        return ["the linearisation at the equilibrium is not asymptotically stable: a "
                "controller that makes it so (or method='single' with a higher degree)"]
    if "centring" in r or "equilibrium" in r:
        return ["make the controller's output at the equilibrium the equilibrium input "
                "(e.g. subtract model(z*) from the last layer's bias)"]
    return []


def _fmt(z: np.ndarray) -> str:
    return ", ".join(f"{v:.4g}" for v in z)
