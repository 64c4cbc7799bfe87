"""Why a closed-loop certificate was refused, and what to try next.

:func:`diagnose` reads a refused :class:`~certify.roa.certificate.Certificate` and says
which condition of the programs of :func:`certify.certify` failed, a state where it fails,
and the next thing to try. Which condition: program 1 asks for a V with V − (z_i/h_i)² SOS
(positivity and {V ≤ 1} ⊆ box) and −ΔV − ε‖z‖² nonnegative on the box (the decrease,
Prop. nflstability). Scaling V by c ≥ 1 keeps the first and only strengthens the second,
so when program 1 is infeasible it is the *decrease* that no V of the degree satisfies;
the *level set* program (eq. (sosroa)) and the *rounding* charge come after it.

Where it fails is found by the true closed loop (float64 simulation, not a proof):

1. a linearisation at the equilibrium that is unstable (beyond its finite-difference
   error): no region around it converges, so nothing is simulated;
2. trajectories from a sample of the box ∩ region that do not reach the equilibrium (no
   V can decrease along a trajectory that stays in the box without converging, nor at a
   second equilibrium);
3. otherwise the quadratic V of the linearisation (AᵀPA − P = −I, or AᵀP + PA = −I in
   continuous time) at the sampled states: a state where even it does not decrease, or
   a marginally stable linearisation.

Trajectories run until they decide (converge, come to rest elsewhere, diverge), so slow
convergence is not failure. The suggested smaller region is the box shrunk about the
equilibrium until fresh samples of it all converge. These are hints: only a validated
certificate proves anything.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from certify.loops.trajectories import CAP, REST, STEP, periodic, settle

__all__ = ["Diagnosis", "diagnose"]

SAMPLES = 2000
SHRINK = 0.9  # the suggested region: this fraction of the largest failure-free scaling
FIRST = 256  # the first batch of steps of the simulations (they run on until they decide)
UNSTABLE_HINT = ("a controller that stabilises the linearisation at the equilibrium: no "
                 "region around an unstable equilibrium is a region of attraction, so no "
                 "smaller region, degree or bound can help")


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
    lin = _by_linearisation(cert, z0, zs, strict=True)
    if "unstable" in lin:
        return Diagnosis("decrease", lin["explanation"], lin["state"], lin["evidence"],
                         suggestions=[UNSTABLE_HINT])
    diag = _by_simulation(cert, z0, zs, lo, hi)
    if diag is None:
        diag = _by_linearisation(cert, z0, zs)
    bad = diag.pop("bad", None)
    region = None
    if bad is not None and len(bad):
        region = _shrunk(cert, z0, bad, zs, lo, hi)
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


def _converges(cert: Any, z0: np.ndarray, zs: np.ndarray, lo: np.ndarray, hi: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Which trajectories from ``z0`` reach the equilibrium, and which are undecided
    (:func:`certify.loops.trajectories.settle`, run until each decides, so slow convergence
    is not failure); one that leaves the box may come back, so only divergence (10⁶ box
    widths) counts as leaving."""
    far = 1e6 * (hi - lo)
    _, conv, undecided = settle(cert.controller, cert.plant, z0, zs - far, zs + far, FIRST)
    return conv, undecided


def _by_simulation(cert: Any, z0: np.ndarray, zs: np.ndarray, lo: np.ndarray,
                   hi: np.ndarray) -> dict[str, Any] | None:
    """The sampled state nearest the equilibrium whose trajectory does not reach it."""
    conv, undecided = _converges(cert, z0, zs, lo, hi)
    bad = ~conv & ~undecided
    if not bad.any():
        return None
    i = int(np.argmin(np.where(bad, np.abs(z0 - zs).max(axis=1), np.inf)))
    slow = f" ({int(undecided.sum())} more undecided after {CAP} steps)" \
        if undecided.any() else ""
    return {"state": z0[i], "bad": z0[bad],
            "explanation": f"{int(bad.sum())} of {len(z0)} sampled states of the box do not "
                           f"reach the equilibrium{slow}, so no V decreases on the whole box",
            "evidence": _fate(cert, z0[i], lo, hi)}


def _fate(cert: Any, z: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> str:
    """Where the trajectory from ``z`` first leaves the box, and where it ends."""
    plant, steps, done, last, left = cert.plant, FIRST, 0, z[None], None
    dt = None if plant.time == "discrete" else STEP
    end = "runs on without converging"
    while done < CAP:
        tr = plant.simulate(cert.controller, torch.as_tensor(last), steps, dt=dt).numpy()[0]
        if not np.isfinite(tr).all():
            end = "diverges"
            break
        out = ((tr < lo) | (tr > hi)).any(axis=1)
        if left is None and out.any():
            k = int(np.argmax(out))
            left = f"leaves the box at step {done + k}, at ({_fmt(tr[k])}), and "
        tail = tr[len(tr) // 2:]
        if np.abs(tail - tail[-1]).max() < REST:
            end = f"comes to rest at ({_fmt(tr[-1])})"
            break
        if periodic(tail[None])[0]:
            end = f"ends on a cycle through ({_fmt(tr[-1])})"
            break
        if np.abs(tr[-1]).max() > 1e6 * np.abs(hi - lo).max():
            end = "diverges"
            break
        done, last, steps = done + steps, tr[-1:], 2 * steps
    return f"simulated: its trajectory {left or 'stays in the box and '}{end}"


def _closed_loop(cert: Any) -> tuple[Any, str]:
    """z ↦ F(z) (discrete) or z ↦ f(z, π(z)) (continuous, by a tiny RK4 step), numpy."""
    plant = cert.plant
    if plant.time == "discrete":
        return (lambda z: plant.simulate(cert.controller, torch.as_tensor(z), 1)
                .numpy()[:, 1]), "discrete"
    h = 1e-5
    return (lambda z: (plant.simulate(cert.controller, torch.as_tensor(z), 1, dt=h)
                       .numpy()[:, 1] - z) / h), "continuous"


def _by_linearisation(cert: Any, z0: np.ndarray, zs: np.ndarray, strict: bool = False
                      ) -> dict[str, Any]:
    """The quadratic V of the linearisation at the sampled states (module docstring).
    ``strict``: only whether the linearisation is unstable beyond its finite-difference
    error (then the dict has the key ``unstable``; otherwise it is empty)."""
    from scipy import linalg

    F, time = _closed_loop(cert)
    k, eps = len(zs), 1e-6
    A = np.column_stack([(F(zs + eps * e) - F(zs - eps * e))[0] / (2 * eps)
                         for e in np.eye(k)[:, None, :]])
    eig = np.linalg.eigvals(A)
    # the finite differences of a 1e-5 RK4 step (continuous) err by about 1e-6·|A|
    margin = (1e-6 if time == "discrete" else 1e-4) * max(1.0, np.abs(A).max()) \
        if strict else 0.0
    unstable = (np.abs(eig).max() >= 1 + margin if time == "discrete"
                else eig.real.max() >= margin)
    if strict and not unstable:
        return {}
    if unstable:
        vec = np.real(np.linalg.eig(A)[1][:, int(np.argmax(
            np.abs(eig) if time == "discrete" else eig.real))])
        return {"state": zs + 1e-2 * vec / np.abs(vec).max(),
                "explanation": "the closed loop's linearisation at the equilibrium is "
                               f"unstable (eigenvalues {np.round(eig, 4).tolist()}): no "
                               "Lyapunov function exists",
                "evidence": "along its unstable eigenvector", "unstable": True}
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


def _shrunk(cert: Any, z0: np.ndarray, bad: np.ndarray, zs: np.ndarray, lo: np.ndarray,
            hi: np.ndarray, rounds: int = 6, seed: int = 1
            ) -> dict[str, tuple[float, float]] | None:
    """The box scaled about z* by SHRINK × the largest factor that excludes every failing
    sample (in the norm of the box's half-widths on each side), checked as the next
    diagnosis would check it: fresh samples of the smaller box, and shrunk again past any
    that fail; None when ``rounds`` shrinks do not give a box whose samples all converge."""
    s, rng = 1.0, np.random.default_rng(seed)
    for _ in range(rounds):
        d = bad - zs
        width = np.where(d >= 0, hi - zs, zs - lo) * s
        s *= SHRINK * float(np.min(np.max(np.abs(d) / width, axis=1)))
        if not s > 1e-3:
            return None
        slo, shi = zs - s * (zs - lo), zs + s * (hi - zs)
        fresh = rng.uniform(slo, shi, (len(z0), len(zs)))
        conv, undecided = _converges(cert, fresh, zs, slo, shi)
        bad = fresh[~conv & ~undecided]
        if not len(bad):
            return {v: (float(slo[j]), float(shi[j])) for j, v in enumerate(cert.plant.states)}
    return None


def _hints(cert: Any, region: dict | None, found: bool) -> list[str]:
    opts = cert.details.get("options")
    opts = {} if opts is None else (opts if isinstance(opts, dict) else vars(opts))
    out = []
    if region is not None:
        box = ", ".join(f"{v!r}: ({lo:.3g}, {hi:.3g})" for v, (lo, hi) in region.items())
        out.append(f"a smaller region, region={{{box}}} (fresh samples of it all converge)")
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


_SETUP_HINTS = (  # (words of the refusal, what to try), the first match wins
    ("disturbances", "certify.reach(model, plant, ...) bounds the states under disturbances"),
    ("not the equilibrium input", "make the controller's output at the equilibrium the "
     "equilibrium input (e.g. subtract model(z*) from the last layer's bias), or give the "
     "Plant the matching input_equilibrium="),
    ("non-zero bias", "train without biases or subtract π(0) from the last layer's bias, so "
     "that π(0) = 0 holds exactly; or method='single' (one SOS program, which centres the "
     "loop in floats)"),
    ("not the origin", "shift the plant's states and inputs so that the equilibrium is the "
     "origin, or method='single'"),
    ("not known to map 0 to 0", "method='single' (one SOS program)"),
    ("do not vanish exactly", "write the dynamics so that they vanish exactly at the "
     "equilibrium (exact coefficients), or method='single'"),
    ("centring the plant", "an equilibrium whose values are exact in float64 (e.g. dyadic), "
     "or shift the plant's states so that it is the origin"),
    ("no local certificate", "the linearisation at the equilibrium is unstable or only "
     "marginally stable: no region of attraction exists around it for this controller "
     "(check the closed loop's eigenvalues, e.g. with method='single' and cert.explain())"),
    ("no level of V was proved", "RefineOptions(max_cells=...) or max_depth= (more cells "
     "next to the equilibrium), or a smaller region"),
)


def _setup_hints(cert: Any) -> list[str]:
    """What to try for a refusal before any program, by the words of its reason."""
    return [hint for words, hint in _SETUP_HINTS if words in cert.reason][:1]


def _fmt(z: np.ndarray) -> str:
    return ", ".join(f"{v:.4g}" for v in z)
