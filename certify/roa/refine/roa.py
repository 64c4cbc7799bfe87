"""``refined_roa``: a region of attraction by refinement (docs/certify.md, "Refinement"):
the local certificate (Lemma L), a candidate V (fitted to simulations or the local one),
Theorem A's levels γ₀ < γ proved cell by cell, counterexample-guided refits, and the
:class:`~certify.roa.certificate.Certificate` that carries the proof.
"""

from __future__ import annotations

import logging
import time
from fractions import Fraction
from typing import Any

import numpy as np
import torch
from torch import nn

from certify.errors import InvalidParameterError
from certify.loops.faces import open_sides
from certify.loops.polynomial_model import box_pairs
from certify.loops.progress import note
from certify.loops.trajectories import CAP
from certify.poly.rounding import round_down, round_up
from certify.roa.certificate import Certificate
from certify.roa.refine.affine_piece import piece_or_reason
from certify.roa.refine.annulus import (
    Refinement,
    RefineOptions,
    depth_limit,
    leaf_boundary,
    leaf_labels,
    refine_levels,
)
from certify.roa.refine.candidate import fit_lyapunov, simulate, simulate_samples
from certify.roa.refine.cell_bounds import LoopBounds, positive_quadratic
from certify.roa.refine.envelope import fit_envelope
from certify.roa.refine.expressions import ExactPolynomial, vanishing_denominator
from certify.roa.refine.local import (
    LocalCertificate,
    exact_equilibrium,
    local_certificate,
    origin_refusal,
)
from certify.roa.refine.piece_level import piece_certificate
from certify.roa.refine.piece_shape import piece_shape
from certify.roa.refine.proof import SAMPLES as _SAMPLES
from certify.roa.refine.proof import RefinementProof, cell_sampled_size
from certify.roa.refine.quadratic import shifted_quadratic
from certify.roa.refine.s_procedure import LevelSetProof, ellipsoid_volume, level_form
from certify.roa.refine.user_candidate import user_candidate
from certify.sets.semialgebraic import SemialgebraicSet

__all__ = ["refined_roa", "refinement_applies"]

log = logging.getLogger(__name__)


def _region_box(region: Any, plant) -> dict[str, tuple[float, float]]:
    region = region if region is not None else plant.region
    if region is None:
        raise InvalidParameterError(
            "refinement needs a bounded region: pass region={state: (lo, hi)} or give the "
            "plant a region")
    if not isinstance(region, SemialgebraicSet):
        region = SemialgebraicSet.box(box_pairs(region, plant.states, "region"))
    missing = [s for s in plant.states if s not in region.boxes]
    if missing or region.equalities or any(
            p.degree > 1 or len([v for v in p.vars if p.degree_in(v)]) > 1
            for p in region.inequalities):
        raise InvalidParameterError(
            f"refinement covers a box of the states; the region {region} is not one "
            f"({'no interval for ' + str(missing) if missing else 'extra constraints'}); "
            "pass region={state: (lo, hi)} or method='single'")
    box = {s: (float(region.boxes[s][0]), float(region.boxes[s][1])) for s in plant.states}
    for g in region.inequalities:  # a·x + b ≥ 0 of one state tightens its interval, inward
        used = [v for v in g.vars if g.degree_in(v)]
        if not used:
            if g.coefficient([0] * len(g.vars)) < 0:
                raise InvalidParameterError(f"the region's inequality {g} ≥ 0 is empty")
            continue
        v = used[0]
        a = Fraction(g.coefficient([int(w == v) for w in g.vars]))
        edge = -Fraction(g.coefficient([0] * len(g.vars))) / a
        lo, hi = box[v]
        box[v] = (max(lo, round_up(edge)), hi) if a > 0 else (lo, min(hi, round_down(edge)))
    for s, (lo, hi) in box.items():
        if not (lo < plant.equilibrium[s] < hi):
            raise InvalidParameterError(f"the region's interval {lo, hi} of {s!r} does not "
                                        "contain the equilibrium in its interior")
    return box


def refinement_applies(model: nn.Module, plant, region: Any) -> str | None:
    """None when :func:`refined_roa` applies (a box region, the plant's equilibrium at the
    origin, no disturbances), else why not."""
    try:
        _region_box(region, plant)
    except InvalidParameterError as e:
        return str(e)
    if any(hi > lo for lo, hi in plant.disturbances.values()):
        return "the plant has disturbances"
    return origin_refusal(plant)


def _proof(ref: Refinement, V: ExactPolynomial, loc, box, plant) -> RefinementProof:
    tree = ref.tree
    lo = np.array([b[0] for b in box.values()])
    hi = np.array([b[1] for b in box.values()])
    leaves = tree.leaves()
    labels = leaf_labels(tree.bounds.take(leaves), ref.gamma0, ref.gamma, ref.epsilon,
                         leaf_boundary(tree, leaves, lo, hi, open_sides(plant, box)))
    if (labels == "x").any():  # refine_levels guarantees this; a proof never hides a gap
        raise RuntimeError("an unproved cell survived the refinement")
    by_row = dict(zip(leaves.tolist(), labels.tolist(), strict=True))
    counts = dict(ref.counts)
    for k in ("b", "i", "o"):
        counts[f"leaves_{k}"] = int(np.sum(labels == k))
    return RefinementProof(V, ref.gamma0, ref.gamma, ref.epsilon, loc.V, loc.gamma, loc.box,
                           box, tree.edges, tree.encode(by_row.__getitem__), counts, loc.kind)


def _equilibrium_box(loc) -> dict[str, float]:
    """Per state, a bound on |z_e,i| ≤ √((P⁻¹)ᵢᵢ)·‖z_e‖_P (the local certificate's drift)."""
    from certify.roa.refine.local import _inverse_diagonal

    q = loc.V.as_dict()
    states = loc.V.vars
    n = len(states)
    P = [[Fraction(0)] * n for _ in range(n)]
    for a, c in q.items():
        i, j = [k for k in range(n) for _ in range(a[k])]
        P[i][j] = P[j][i] = c if i == j else c / 2
    inv = _inverse_diagonal(P)
    return {s: float(np.sqrt(float(d)) * loc.drift * (1 + 1e-9)) for s, d in
            zip(states, inv, strict=True)}


def _area(V: ExactPolynomial, ref: Refinement) -> float:
    """The volume of {V ≤ γ} ∩ R by Monte Carlo within the leaves that can meet it (least V
    ≤ γ; the others lie outside it): :func:`cell_sampled_size`, the number a saved proof's
    :meth:`RefinementProof.size` recomputes."""
    t = ref.tree
    leaves = t.leaves()
    leaves = leaves[t.bounds.v_lo[leaves] <= ref.gamma]
    return cell_sampled_size(V, ref.gamma, t.lo[leaves], t.hi[leaves])


def _at(ref: Refinement, row: int) -> str:
    t = ref.tree
    c = 0.5 * (t.lo[row] + t.hi[row])
    w = t.hi[row] - t.lo[row]
    return "(" + ", ".join(f"{a:.3g}±{b / 2:.2g}" for a, b in zip(c, w, strict=True)) + ")"


def shortfall(ref: Refinement, V: ExactPolynomial, loc, lo: np.ndarray, hi: np.ndarray,
              opt: RefineOptions, rec: dict) -> str:
    """Why the proved level is no larger: what capped γ and where, the local certificate's
    box, V's sign on the box and the fit's sampled decrease region."""
    parts = []
    if ref.limit in ("sample", "face"):
        z = ", ".join(f"{v:.3g}" for v in ref.limit_point)
        v = float(V.evaluate(ref.limit_point[None])[0])
        parts.append(f"V does not decrease at the sampled state ({z}), where V = {v:.3g}"
                     if ref.limit == "sample" else
                     f"V = {v:.3g} on the box's boundary at the sampled state ({z}) (in "
                     "continuous time Theorem A needs V > γ there)")
    elif ref.limit:
        where = _at(ref, ref.limit_row)
        v = float(ref.tree.bounds.v_lo[ref.limit_row])
        lb = np.array([b for _, b in loc.box.values()])
        c = 0.5 * (ref.tree.lo[ref.limit_row] + ref.tree.hi[ref.limit_row])
        near = bool(np.all(np.abs(c) <= 4 * lb))
        place = (" next to the equilibrium (within 4× the local certificate's box)" if near
                 else "")
        if ref.limit == "depth":
            parts.append(f"{ref.counts.get('failed', 0)} cells of the smallest size "
                         f"(max_depth={depth_limit(len(lo), opt)}) fail Theorem A, the first "
                         f"at {where}{place}, V ≥ {v:.3g} there (raise max_depth only if the cells "
                         "are still large against the distance to the equilibrium)")
        elif ref.limit == "budget":
            parts.append(f"the cell budget (max_cells={opt.max_cells:,}, "
                         f"{ref.counts.get('cells', 0):,} bounded) ran out with cells open, "
                         f"the lowest at {where}{place}, V ≥ {v:.3g} (raise max_cells)")
        else:
            parts.append(f"the time limit (time_limit={opt.time_limit} s) was reached with "
                         f"cells open, the lowest at {where}{place}, V ≥ {v:.3g} (raise "
                         "time_limit)")
    parts.append(f"γ₀ = {ref.gamma0:.3g}, the local certificate ({_local_name(loc)}) holds on "
                 + "{" + ", ".join(f"{s}: ±{b:.2g}" for s, (_, b) in loc.box.items()) + "}")
    z = np.random.default_rng(1).uniform(lo, hi, (20_000, len(lo)))
    vmin = float(V.evaluate(z).min())
    if vmin < 0:
        parts.append(f"V is negative at sampled states of the box (min {vmin:.3g}): not a "
                     "positive definite candidate")
    if "sampled_area" in rec:
        parts.append(f"the fitted V's sampled decrease region is {rec['sampled_area']:.3g} "
                     f"of a sampled true region {rec.get('true_area', float('nan')):.3g}")
    return "; ".join(parts)


def _local_name(loc: LocalCertificate) -> str:
    return "Lemma L" if loc.kind == "Lemma L" else f"Lemma L, on the controller's {loc.kind}"


def _on_piece(cert: Certificate, model: nn.Module, plant, loc: LocalCertificate,
              box: dict[str, tuple[float, float]], V_user: Any, time_limit: float | None
              ) -> LocalCertificate:
    """The local certificate on the controller's affine piece
    (:mod:`certify.roa.refine.piece_level`) with the user's V when it is a quadratic form,
    else (in three states or more) with the quadratic V chosen on the piece from Lemma L's
    (:mod:`certify.roa.refine.piece_shape`), or Lemma L's V, when the controller has one
    and it proves a larger ellipsoid; else ``loc``. ``time_limit``: seconds after which no
    round of the choice and no program of the level search starts."""
    piece = piece_or_reason(model, plant)
    if isinstance(piece, str):
        return loc
    t0 = time.perf_counter()
    user = isinstance(V_user, ExactPolynomial) and positive_quadratic(V_user)
    V = V_user if user else loc.V
    if not user and plant.n_states >= 3:
        note("choosing a quadratic V on the controller's affine piece")
        shaped = piece_shape(model, plant, loc.V, box, time_limit=time_limit)
        cert.timings["piece_shape"] = time.perf_counter() - t0
        V = loc.V if shaped is None else shaped
    left = None if time_limit is None else max(0.0, time_limit - (time.perf_counter() - t0))
    got = piece_certificate(model, plant, V, box, time_limit=left)
    if isinstance(got, str) and V is not loc.V and V is not V_user:
        log.info("refine: the V chosen on the affine piece proves no level (%s); Lemma L's "
                 "V instead", got)
        got = piece_certificate(model, plant, loc.V, box, time_limit=left)
    if isinstance(got, str):
        log.info("refine: no local certificate on the affine piece (%s)", got)
        cert.details["affine_piece"] = got
        return loc
    if ellipsoid_volume(got.V, got.gamma) <= ellipsoid_volume(loc.V, loc.gamma):
        return loc
    log.info("refine: local certificate on the affine piece γ_loc = %.4g", got.gamma)
    return got


def _by_level_set(cert: Certificate, model: nn.Module, plant, V: ExactPolynomial,
                  box: dict[str, tuple[float, float]], mode: str) -> bool:
    """The level-set form (:mod:`certify.roa.refine.s_procedure`) for the candidate ``V``,
    tried before cells; fills ``cert`` and returns True when it proves a level γ > 0."""
    t0 = time.perf_counter()
    got = level_form(model, plant, V, box)
    cert.timings["level_set"] = time.perf_counter() - t0
    if isinstance(got, str):
        log.info("refine: no level-set form for the %s V (%s); cells instead", mode, got)
        cert.details["level_set"] = got
        return False
    gamma, sol = got
    cert.solutions["level_set"] = sol
    cert.proof = LevelSetProof(V, gamma, dict(box))
    cert.V = cert.proof.polynomial()
    cert.gamma = gamma
    size = cert.proof.size()
    if plant.n_states == 2:
        cert.area = size
    else:
        cert.volume = size
    cert.details.update(method="level set", candidate=mode)
    cert.certified = True
    cert.reason = (f"region of attraction {{V ≤ {gamma:.4g}}} ⊆ region by the level-set form "
                   f"(V̇ ≠ 0 on {{V < ρ}} \\ {{0}}, ρ = {sol.validated_bound:.6g}, validated; "
                   f"the {mode} quadratic V)")
    return True


def fit_plan(n: int, opt: RefineOptions, mode: str, continuous: bool = False
             ) -> list[tuple[str, int]]:
    """The candidates in order: the user's V alone, or the local quadratic V, then (in three
    states or more) the shifted quadratic (:mod:`certify.roa.refine.quadratic`), then the
    fits of ``lyapunov_degree`` and their counterexample-guided refits: in continuous time
    and three states or more the envelope fit (:mod:`certify.roa.refine.envelope`), else
    the linear program (:mod:`certify.roa.refine.candidate`; in three states or more a
    degree-4 fit first). :func:`refined_roa` ends the plan at the first fit whose sampled
    decrease region is not larger than the region already proved."""
    if mode == "user":
        return [("user", 0)]
    plan = [("local", 2)] if mode != "fit" else []
    if mode == "auto" and n >= 3:
        plan.append(("quadratic", 2))
    if mode != "local":
        if continuous and n >= 3:
            return plan + [("envelope", opt.lyapunov_degree)] * (1 + opt.cegis_rounds)
        if n >= 3 and opt.lyapunov_degree > 4:
            plan.append(("fit", 4))
        plan += [("fit", opt.lyapunov_degree)] * (1 + opt.cegis_rounds)
    return plan


def refined_roa(model: nn.Module, plant, region: Any = None,
                options: RefineOptions | None = None) -> Certificate:
    """A region of attraction {V ≤ γ} ∩ region of ``plant`` + ``model`` by refinement
    (module docstring). ``certified`` is False, with the reason, when the loop has
    disturbances, the plant's equilibrium is not the origin, a plant denominator vanishes
    on the region, Lemma L holds on no box (an unstable or marginal linearisation, or a
    fixed point too far from the origin), or the fit fails. A fixed point that is not
    exactly the origin (biases) makes the claim about the loop's unique equilibrium near it
    (docs/certify.md, "Networks with biases")."""
    opt = options or RefineOptions()
    t_start = time.perf_counter()
    box = _region_box(region, plant)
    states = tuple(plant.states)
    lo = np.array([box[s][0] for s in states])
    hi = np.array([box[s][1] for s in states])
    reg = SemialgebraicSet.box(box)
    cert = Certificate(False, "", "roa", None, None, states, reg, {}, {}, plant, model,
                       box=box)  # model None: V is over the user states
    if any(p.dtype != torch.float64 for p in model.parameters()):
        raise InvalidParameterError("the controller must be float64 (model.double())")
    if any(hi_ > lo_ for lo_, hi_ in plant.disturbances.values()):
        cert.reason = ("the plant has disturbances: asymptotic stability of an equilibrium "
                       "cannot hold under persistent disturbances (use reachability)")
        return cert
    why = origin_refusal(plant)
    if why is not None:
        cert.reason = f"refinement needs the equilibrium at the origin: {why}"
        return cert
    sat = dict(zip(plant.inputs, plant.input_saturation or (), strict=False))
    why = vanishing_denominator(plant.dynamics, states, box, {**plant.parameters, **sat})
    if why is not None:
        cert.reason = why
        return cert
    inexact = exact_equilibrium(model, plant)
    note("local certificate (Lemma L)")
    probe = LoopBounds(model, plant, ExactPolynomial.from_dict(states, {}), box, None, 0.0, {})
    loc = local_certificate(probe, box, exact=inexact is None)
    cert.timings["local"] = time.perf_counter() - t_start
    if loc is None:
        cert.reason = ("no local certificate: the linearisation's Lyapunov function does not "
                       "decrease on any box around the equilibrium (Lemma L) — the "
                       "equilibrium is unstable or only marginally stable"
                       + ("" if inexact is None else f", or the offset of the fixed point "
                          f"({inexact}) is too large for the contraction argument"))
        return cert
    log.info("refine: local certificate γ_loc = %.4g on %s", loc.gamma, loc.box)
    sims = truth = None
    mode = opt.candidate if isinstance(opt.candidate, str) else "user"
    V_user = None
    if mode == "user":
        V_user = user_candidate(opt.candidate, states)
        if plant.time == "continuous" and not isinstance(V_user, ExactPolynomial):
            V_user.lie()  # raises: a module V is for discrete time
    if inexact is None and opt.level_set:
        loc = _on_piece(cert, model, plant, loc, box, V_user, opt.time_limit)
        cert.timings["local"] = time.perf_counter() - t_start
    if mode not in ("local", "user"):
        t0 = time.perf_counter()
        note("simulating the true region of attraction", trajectories=opt.samples * 5 // 4)
        sims = simulate_samples(model, plant, lo, hi, opt.samples, opt.seed)
        truth = float(np.prod(hi - lo) * sims[2][:opt.samples].mean())
        cert.timings["simulate"] = time.perf_counter() - t0
        cert.details["simulated_area"] = truth
        cert.details["simulated_undecided"] = sims[3]
        if sims[3]:
            log.info("refine: %d of %d simulated trajectories neither converged nor left the "
                     "box in %d steps (counted as not converging)", sims[3], len(sims[2]), CAP)
    if opt.level_set and mode in ("local", "user"):
        V0 = loc.V if mode == "local" else V_user
        if isinstance(V0, ExactPolynomial) and _by_level_set(cert, model, plant, V0, box, mode):
            cert.timings["total"] = time.perf_counter() - t_start
            return cert
    best: tuple[float, ExactPolynomial, Refinement, dict] | None = None
    tried: list[ExactPolynomial] = []  # the V of each round, in order
    extra = outside = None
    plan = fit_plan(len(states), opt, mode, plant.time == "continuous")
    # decrease rows outside the local box in discrete time; in continuous time over the
    # first quarter of the steps (Van der Pol: 13.12 against 12.96, docs/certify.md)
    near = np.array([loc.box[s][1] for s in states]) if plant.time == "discrete" else None
    for rnd, (kind, degree) in enumerate(plan):
        t0 = time.perf_counter()
        if kind == "local":
            V, rec = loc.V, {"candidate": "local"}
        elif kind == "user":
            V, rec = V_user, {"candidate": "user"}
        elif kind == "envelope":
            note(f"fitting a degree-{degree} V to the trajectories' box envelope", round=rnd,
                 proved=None if best is None else best[0])
            V, rec = fit_envelope(model, plant, lo, hi, degree, sims, opt.samples,
                                  seed=opt.seed + rnd, extra=extra, outside=outside)
            rec.update(candidate="envelope", degree=degree)
        elif kind == "quadratic":
            note("choosing a shifted quadratic V", round=rnd)
            V, rec = shifted_quadratic(model, plant, box, loc.V, seed=opt.seed), \
                {"candidate": "quadratic"}
            if V is None:
                cert.details[f"round {rnd}"] = {"area": None, "skipped": True, **rec}
                continue
        else:
            note(f"fitting a degree-{degree} V to the simulations", round=rnd,
                 proved=None if best is None else best[0])
            V, rec = fit_lyapunov(model, plant, lo, hi, degree, n=opt.samples,
                                  seed=opt.seed, extra=extra, sims=sims, quadratic=loc.V,
                                  outside=outside, enough=opt.enough,
                                  near=near)
            rec.update(candidate="fit", degree=degree)
        cert.timings[f"fit #{rnd}"] = time.perf_counter() - t0
        if V in tried:  # the same V proves the same cells: a round would repeat one exactly
            log.info("refine round %d: the refit V is round %d's; no cells for it", rnd,
                     tried.index(V))
            cert.details[f"round {rnd}"] = {"area": None, "skipped": True,
                                            "repeats": tried.index(V), **rec}
            break
        tried.append(V)
        if best is not None and rec.get("sampled_area", np.inf) <= best[0]:
            log.info("refine round %d: the fitted V's sampled decrease region (%.4g) is not "
                     "larger than the proved %.4g; no cells for it", rnd,
                     rec["sampled_area"], best[0])
            cert.details[f"round {rnd}"] = {"area": None, "skipped": True, **rec}
            if kind in ("fit", "envelope"):  # a higher degree did no better where measured
                break
            continue
        t0 = time.perf_counter()
        bounds = LoopBounds(model, plant, V, box, loc.V, loc.gamma, loc.box)
        ref = refine_levels(bounds, lo, hi, opt)
        cert.timings[f"cells #{rnd}"] = time.perf_counter() - t0
        area = _area(V, ref)
        log.info("refine round %d (%s V): γ₀ = %.4g, γ = %.4g, area ≈ %.4g, %s", rnd, kind,
                 ref.gamma0, ref.gamma, area, ref.counts)
        cert.details[f"round {rnd}"] = {"gamma0": ref.gamma0, "gamma": ref.gamma,
                                        "area": area, **ref.counts, **rec}
        if best is None or area > best[0] or (area == best[0] and ref.gamma > best[2].gamma):
            best = (area, V, ref, rec)
        if truth is not None and best[0] >= opt.enough * truth:
            break  # already `enough` of the simulated truth
        if kind not in ("fit", "envelope") or rnd + 1 == len(plan):
            continue
        if not len(ref.failed):
            break  # nothing left to prove with this V
        rows = ref.failed[:2000]
        t = ref.tree
        pts = np.concatenate([0.5 * (t.lo[rows] + t.hi[rows])] + [
            np.random.default_rng(rnd).uniform(t.lo[rows], t.hi[rows]) for _ in range(2)])
        note("simulating from the failed cells", states=len(pts))
        _, conv, _ = simulate(model, plant, pts, lo, hi)
        extra = pts[conv] if extra is None else np.vstack([extra, pts[conv]])
        outside = pts[~conv] if outside is None else np.vstack([outside, pts[~conv]])
    area, V, ref, rec = best
    if not ref.gamma > 0 or area <= 0:
        what = (f"no level of V was proved (γ = {ref.gamma:.3g})" if not ref.gamma > 0 else
                f"the proved set {{V ≤ {ref.gamma:.3g}}} holds none of {_SAMPLES:,} samples "
                "of the cells that can meet it, so no region of measurable size is claimed")
        cert.reason = f"{what}: {shortfall(ref, V, loc, lo, hi, opt, rec)}"
        cert.details["refused"] = {"gamma": ref.gamma, "gamma0": ref.gamma0, **ref.counts}
        cert.timings["total"] = time.perf_counter() - t_start
        return cert
    proof = _proof(ref, V, loc, box, plant)
    cert.proof = proof
    area = proof.size()  # the saved proof's own number (:meth:`RefinementProof.size`)
    cert.V = proof.polynomial()
    cert.gamma = ref.gamma
    cert.details.update(gamma0=ref.gamma0, local=repr(loc), method="refinement",
                        cells=proof.counts)
    if plant.n_states == 2:
        cert.area = area
    else:
        cert.volume = area
    cert.certified = True
    cert.reason = (f"region of attraction {{V ≤ {ref.gamma:.4g}}} ∩ region by refinement "
                   f"(Theorem A): {proof.counts.get('leaves_b', 0)} cells proved by bounds, "
                   f"γ₀ = {ref.gamma0:.4g} from the local certificate ({_local_name(loc)})")
    if ref.gamma <= ref.gamma0:
        cert.reason += (f"; only the level γ₀ of the local certificate was proved (area "
                        f"≈ {area:.3g} of the box's {np.prod(hi - lo):.3g}): "
                        f"{shortfall(ref, V, loc, lo, hi, opt, rec)}")
    if inexact is not None:
        zb = _equilibrium_box(loc)
        cert.details["equilibrium_box"] = zb
        cert.reason += (f"; of the loop's unique equilibrium z_e in the local ellipsoid, "
                        f"|z_e| ≤ {max(zb.values()):.2g} per state, not exactly the origin: "
                        f"{inexact}")
    cert.timings["total"] = time.perf_counter() - t_start
    return cert
