"""``certify.load(path)``: a saved :class:`~certify.roa.certificate.Certificate` read
back, and re-validated against its plant and controller.

Re-validation re-proves the saved claim from the saved V alone: the loop is rebuilt from
the plant, the controller and the saved options exactly as :func:`certify.certify` builds
it, V is fixed to the saved coefficients (exact float64 numbers), and the Lyapunov
program's containment and decrease conditions (Prop. nflstability), the rounding charge
and, for ``task="roa"``, the level set {V ≤ γ} (eq. (sosroa)) with at least the saved γ
are solved for their multipliers only and checked by the independent validation. Nothing
of the saved solver output is trusted.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

from torch import nn

from certify.errors import InvalidParameterError
from certify.loops.loop import Loop, parameter_vertices
from certify.poly.polynomial import Polynomial
from certify.roa.certificate import Certificate, read
from certify.roa.elimination import reduce_quadratic
from certify.roa.level_set import level_program, quadratic_area
from certify.roa.lyapunov import _containment, _decrease_constraints, solve_program
from certify.roa.margin import charged
from certify.roa.options import CertifyOptions
from certify.roa.refine.annulus import RefineOptions
from certify.roa.refine.proof import RefinementProof
from certify.roa.refine.s_procedure import LevelSetProof
from certify.sos import SOSProgram

__all__ = ["load", "rederive", "revalidate"]


def load(path: str | Path, plant: Any = None, controller: nn.Module | None = None,
         check: bool = True) -> Certificate:
    """The certificate saved at ``path`` (:meth:`Certificate.save`). With ``plant`` and
    ``controller`` (their fingerprints must match the saved ones) and ``check=True`` a
    saved *certified* claim is re-validated (:func:`revalidate`); if that fails the
    returned certificate is not certified and its reason says why."""
    cert = read(path, plant, controller)
    proof = cert.details["saved"].get("proof")
    if proof is not None:
        cert.proof = (LevelSetProof if proof.get("kind") == "level set" else
                      RefinementProof).from_json(proof)
    if check and cert.certified:
        why = rederive(cert)
        if why is not None:
            cert.certified = False
            cert.reason = f"the saved file does not hold: {why}"
    if check and cert.certified and plant is not None and controller is not None:
        revalidate(cert)
    return cert


def _differs(saved: float | None, derived: float | None, tol: float) -> bool:
    if saved is None or derived is None:
        return saved is not derived
    return not abs(float(saved) - derived) <= tol + 1e-9 * max(1.0, abs(derived))


def rederive(cert: Certificate) -> str | None:
    """Every field a certificate derives from its proof computed again from the proof's own
    data (V from the proof or from V_centered and the centre, the area or volume of
    {V ≤ γ} ∩ box), and set; the first saved field that disagrees, named, else None."""
    p = cert.proof
    if p is not None:
        V = p.polynomial()
        for name, saved, derived in (("V", cert.V, V), ("gamma", cert.gamma, p.gamma),
                                     ("box", cert.box, p.region_box)):
            if saved != derived:
                return f'"{name}" is not the proof\'s'
        try:
            size, tol = p.size(), 0.0  # the same samples of the same cells: the same number
        except ValueError as err:
            return f'"proof" cells do not decode: {err}'
    else:
        Vc = cert.details.get("V_centered")
        if Vc is None or cert.V is None:
            return '"V" or "V_centered" is missing'
        centre = cert.details.get("center", {})
        V = Vc.subs({s: Polynomial.variable(s) - centre[s] for s in Vc.vars
                     if centre.get(s, 0.0) != 0.0})
        if V != cert.V:
            return '"V" is not "V_centered" shifted by "center" (the V that was proved)'
        size, tol = _single_size(cert, Vc), 0.0
    if cert.task != "roa" or cert.gamma is None:
        return None
    field = "area" if len(cert.box) == 2 else "volume"
    saved = getattr(cert, field)
    if size is not None and _differs(saved, size, tol):
        return f'"{field}" = {saved} is not the recomputed {size:.6g}'
    return None


def _single_size(cert: Certificate, Vc: Polynomial) -> float | None:
    """The size a single-program certificate reports: the exact ellipse area of a quadratic
    V in two user states, else the Monte Carlo estimate (None where V is over recast states
    and the plant is not given)."""
    if cert.task != "roa" or cert.gamma is None:
        return None
    states = tuple(cert.box)
    if len(states) == 2 and tuple(cert.states) == states:
        exact = quadratic_area(Vc, states, cert.gamma)
        if exact is not None:
            return exact
    if tuple(cert.states) != states and cert.model is None:
        return None
    return cert.estimate_size()


def _options(saved: Any) -> CertifyOptions:
    if isinstance(saved, CertifyOptions):
        return saved
    names = {f.name for f in dataclasses.fields(CertifyOptions)}
    kept = {k: v for k, v in (saved or {}).items() if k in names}
    if isinstance(kept.get("refine"), dict):  # the executor is where cells ran, not saved
        names = {f.name for f in dataclasses.fields(RefineOptions)} - {"executor"}
        kept["refine"] = RefineOptions(**{k: v for k, v in kept["refine"].items()
                                          if k in names})
    if isinstance(kept.get("cliques"), list):
        kept["cliques"] = [tuple(c) for c in kept["cliques"]]
    return CertifyOptions(**kept)


def revalidate(cert: Certificate) -> bool:
    """Re-prove ``cert``'s claim (module docstring; a refined certificate's proof is
    re-checked from scratch, :meth:`Certificate.verify`) for its plant and controller;
    sets ``cert.certified``, ``cert.reason`` and ``cert.details["revalidation"]``; returns
    whether it holds."""
    if cert.plant is None or cert.controller is None:
        raise InvalidParameterError("re-validation needs the plant and the controller: "
                                    "certify.load(path, plant=..., controller=...)")
    t0 = time.perf_counter()
    if cert.proof is not None:
        ok = cert.verify()
        why = cert.details["verify"]
    else:
        ok, why = _reprove(cert)
    cert.details["revalidation"] = {"ok": ok, "why": why,
                                    "seconds": time.perf_counter() - t0}
    if not ok:
        cert.certified = False
        cert.reason = f"re-validation failed: {why}"
    return ok


def _reprove(cert: Certificate) -> tuple[bool, str]:
    """The saved V's conditions solved again for their multipliers: (holds, why)."""
    Vc = cert.details.get("V_centered")
    if Vc is None:
        raise InvalidParameterError("the certificate has no V to re-validate")
    opts = _options(cert.details.get("options"))
    loop = Loop(cert.controller, cert.plant, cert.region, cert.box, opts.taylor_degree,
                opts.bounds, opts.linear)
    saved_centre = cert.details.get("center", {})
    if any(saved_centre.get(s, 0.0) != loop.center[s] for s in loop.states):
        return False, '"center" is not the rebuilt loop\'s centre'
    loop.network_degree, loop.terms = opts.network_degree, opts.terms
    reduce_quadratic(loop, opts)
    vertices = parameter_vertices(loop, opts.lyapunov_degree)
    prog = SOSProgram()
    _containment(prog, loop, Vc, opts.lyapunov_degree)
    _, ledger = _decrease_constraints(prog, loop, Vc, opts.multiplier_degree, opts.epsilon,
                                      opts.cliques, vertices)
    sol = solve_program(prog, opts.solver, False)
    cert.solutions["revalidation"] = sol
    ok, why = (False, f"the saved V is not re-proved: {sol.status}, "
               f"{sol.validation.reason if sol.validation else 'not validated'}")
    if sol.validated:
        ok, why = charged(loop, Vc, sol, vertices, ledger)
    if ok and cert.task == "roa" and (loop.region_ineqs or (cert.gamma or 0) > 1.0):
        lprog, gamma = level_program(loop, Vc, opts.lyapunov_degree)
        lprog.add(gamma >= float(cert.gamma))
        lsol = solve_program(lprog, opts.solver, False)
        cert.solutions["revalidation level set"] = lsol
        ok = bool(lsol.validated and lsol.validated_bound is not None
                  and lsol.validated_bound >= cert.gamma)
        if not ok:
            why = f"the saved level γ = {cert.gamma:.6g} is not re-proved ({lsol.status})"
    return ok, why
