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
from certify.roa.certificate import Certificate, read
from certify.roa.elimination import reduce_quadratic
from certify.roa.level_set import level_program
from certify.roa.lyapunov import _containment, _decrease_constraints, solve_program
from certify.roa.margin import charged
from certify.roa.options import CertifyOptions
from certify.roa.refine.annulus import RefineOptions
from certify.roa.refine.proof import RefinementProof
from certify.roa.refine.s_procedure import LevelSetProof
from certify.sos import SOSProgram

__all__ = ["load", "revalidate"]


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
    if check and cert.certified and plant is not None and controller is not None:
        revalidate(cert)
    return cert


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
