"""A local certificate on the controller's affine piece (docs/certify.md, "The affine
piece"): for a quadratic V = zᵀPz and a level ρ at which the ellipsoid {V ≤ ρ} lies in the
piece's polytope (:mod:`certify.roa.refine.affine_piece`) and in the region's box, the
closed loop on the ellipsoid is the plant with u = K z, its sin, cos and exp terms enclosed
by Taylor polynomials of degree 2 with sector-bounded remainders r
(:mod:`certify.loops.enclosure`). The decrease ΔV(z, r) = V(F(z, r)) − V(z) (continuous
time: ∇V·f) is formed in exact rationals and bounded above by a float polynomial U
(:func:`certify.loops.polynomial_model.upper_polynomial`); one Positivstellensatz program
(paper, eq. (psatz))

    −U − ε‖z‖² = σ₀ + σ₁(ρ − V) + Σₖ σₖ·(sector k),   σ SOS,

validated by the SOS engine's checks, proves ΔV ≤ −ε‖z‖²/2 on {V ≤ ρ}: the ellipsoid is
invariant and every trajectory from it converges to the origin, a region of attraction in
the sense of Lemma L. The level is searched from the largest ρ the polytope and the box
allow, halving on failure, then bisected."""

from __future__ import annotations

import itertools
import logging
import math
import time
from fractions import Fraction
from typing import Any

import numpy as np
import sympy as sp
from torch import nn

from certify.errors import ProgramTooLargeError
from certify.loops.enclosure import affine_box, enclose
from certify.loops.polynomial_model import remainder_sector, upper_polynomial
from certify.loops.progress import note
from certify.poly.polynomial import Polynomial
from certify.poly.rounding import is_float, round_down
from certify.roa.refine.affine_piece import AffinePiece, piece_or_reason
from certify.roa.refine.cell_bounds import quadratic_matrix
from certify.roa.refine.expressions import ExactPolynomial, exact_floats
from certify.roa.refine.local import LocalCertificate, inverse
from certify.sets.semialgebraic import SemialgebraicSet
from certify.sos import SOSProgram

__all__ = ["piece_certificate", "piece_holds"]

log = logging.getLogger(__name__)

KIND = "affine piece"
_ENCLOSED = (sp.sin, sp.cos, sp.exp)


def _largest_level(piece: AffinePiece, Pinv: list[list[Fraction]],
                   region_box: dict[str, tuple[float, float]], states: tuple[str, ...]
                   ) -> tuple[Fraction, str]:
    """The largest ρ with {zᵀPz ≤ ρ} inside every face w·z + b ≥ 0 (ρ ≤ b²/wᵀP⁻¹w) and the
    box (ρ ≤ room²/(P⁻¹)ᵢᵢ), exactly, and what limits it."""
    n = len(states)
    best, why = None, ""
    for w, b, label in piece.faces:
        q = sum((w[i] * Pinv[i][j] * w[j] for i in range(n) for j in range(n) if w[i] and w[j]),
                Fraction(0))
        if q > 0 and (best is None or b * b / q < best):
            best, why = b * b / q, label
    for i, s in enumerate(states):
        room = Fraction(min(-region_box[s][0], region_box[s][1]))
        if best is None or room * room / Pinv[i][i] < best:
            best, why = room * room / Pinv[i][i], f"the region's interval of {s!r}"
    return best, why


def _half_widths(Pinv: list[list[Fraction]], rho: Fraction) -> list[float]:
    """Floats h ≥ √(ρ (P⁻¹)ᵢᵢ), the half widths of the ellipsoid's bounding box."""
    out = []
    for i in range(len(Pinv)):
        need = rho * Pinv[i][i]
        h = math.nextafter(math.sqrt(float(need)), math.inf)
        while Fraction(h) ** 2 < need:
            h = math.nextafter(h, math.inf)
        out.append(h)
    return out


class _Program:
    """The decrease on the piece at one level ρ (module docstring)."""

    def __init__(self, plant: Any, piece: AffinePiece, V: ExactPolynomial,
                 P: list[list[Fraction]], Pinv: list[list[Fraction]], rho: Fraction):
        self.states = tuple(plant.states)
        n = len(self.states)
        half = _half_widths(Pinv, rho)
        boxes = {s: (-h, h) for s, h in zip(self.states, half, strict=True)}
        zs = [sp.Symbol(s) for s in self.states]
        u = {sp.Symbol(v): sum((sp.Rational(k.numerator, k.denominator) * z
                                for k, z in zip(row, zs, strict=True) if k),
                               sp.Rational(c.numerator, c.denominator))
             for v, row, c in zip(plant.inputs, piece.K, piece.c, strict=True)}
        dyn = [exact_floats(sp.sympify(e)).xreplace(u) for e in plant.dynamics]
        self.enclosures = []
        replace: dict[Any, Any] = {}
        for e in dyn:
            for atom in sorted(e.atoms(*_ENCLOSED), key=str):
                if atom in replace:
                    continue
                arg = atom.args[0]
                enc = enclose(type(atom).__name__, arg, arg.xreplace(dict.fromkeys(zs, 0)),
                              affine_box(arg, boxes), 2, f"r{len(self.enclosures)}")
                self.enclosures.append(enc)
                replace[atom] = enc.taylor + sp.Symbol(enc.remainder)
        self._arguments = sp.lambdify(zs, [e.argument - e.exact_center for e in self.enclosures],
                                      modules="numpy")
        self.names = self.states + tuple(e.remainder for e in self.enclosures)
        gens = [sp.Symbol(v) for v in self.names]
        f = [sp.Poly(sp.expand(e.xreplace(replace)), *gens, domain="QQ") for e in dyn]
        self._image = sp.lambdify(gens, [fi.as_expr() for fi in f], modules="numpy")
        unit = [tuple(int(k == j) for k in range(len(gens))) for j in range(n)]
        self.linear = np.array([[float(fi.as_dict().get(e, 0)) for e in unit] for fi in f])
        Pq = [[sp.Rational(v.numerator, v.denominator) for v in row] for row in P]
        zero = sp.Poly(0, *gens, domain="QQ")
        if plant.time == "discrete":
            z = [sp.Poly(s, *gens, domain="QQ") for s in zs]
            dv = sum((Pq[i][j] * (f[i] * f[j] - z[i] * z[j]) for i in range(n)
                      for j in range(n) if Pq[i][j]), zero)
        else:
            dv = sum((2 * Pq[i][j] * sp.Poly(zs[j], *gens, domain="QQ") * f[i]
                      for i in range(n) for j in range(n) if Pq[i][j]), zero)
        origin = (0,) * len(self.names)  # F(0) (continuous f(0)) ≠ 0, exactly
        self.offset = any(fi.as_dict().get(origin, 0) != 0 for fi in f)
        terms = {m: (Fraction(int(c.p), int(c.q)), Fraction(0)) for m, c in dv.terms()}
        self.U = upper_polynomial(terms, self.names, "the decrease on the affine piece")
        quad = np.zeros((n, n))  # −U's quadratic form in z: the linearisation's decrease
        for (a, c) in zip(self.U.exponents.tolist(), self.U.coeffs.tolist(), strict=True):
            if sum(a) == 2 and sum(a[:n]) == 2:
                i, j = [k for k in range(n) for _ in range(a[k])]
                quad[i, j] -= c / (1 if i == j else 2)
                quad[j, i] = quad[i, j]
        self.rate = float(np.linalg.eigvalsh(quad).min())
        self.eps = self.rate / 100  # 1 % of the linearisation's rate (a larger margin solves
        # slower)
        boxes.update({e.remainder: (-e.bound, e.bound) for e in self.enclosures})
        self.boxes = boxes
        self.V = Polynomial.from_terms(self.names, [a + (0,) * len(self.enclosures)
                                                    for a, _ in V.terms],
                                       [float(c) for _, c in V.terms])
        self.rho = rho
        self.failures = np.zeros((0, n))
        self._chol = np.linalg.cholesky(np.array([[float(v) for v in row] for row in P]))

    def corners(self, z: np.ndarray) -> list[np.ndarray]:
        """The remainders at each corner of their sector intervals at the rows of ``z``,
        one (rows × remainders) array per corner."""
        m = len(z)
        sides = []
        for e, d in zip(self.enclosures, self._arguments(*z.T) if self.enclosures else [],
                        strict=True):
            d = np.broadcast_to(np.asarray(d, dtype=np.float64), (m,))
            a, b = (float(t) for t in e.sector)
            sides.append((np.maximum(np.minimum(a * d, b * d), -e.bound),
                          np.minimum(np.maximum(a * d, b * d), e.bound)))
        return [np.stack([side[c] for side, c in zip(sides, corner, strict=True)], axis=1)
                if sides else np.zeros((m, 0))
                for corner in itertools.product(*[(0, 1)] * len(sides))]

    def images(self, z: np.ndarray) -> np.ndarray:
        """F(z, r) (continuous time: f(z, r)) on the piece at the rows of ``z`` for the
        remainders at each corner (:meth:`corners`): corners × rows × states."""
        out = []
        for r in self.corners(z):
            cols = self._image(*np.hstack([z, r]).T)
            out.append(np.stack([np.broadcast_to(np.asarray(c, dtype=np.float64), (len(z),))
                                 for c in cols], axis=1))
        return np.stack(out)

    def _violation(self, z: np.ndarray) -> np.ndarray:
        """max over the remainders in their sectors of U(z, r) + ε‖z‖² at each row of ``z``
        (> 0: the program's requirement fails there). U is convex (discrete time) or
        multi-affine (continuous time) in the remainders, so the largest value on their box
        of sector intervals is at a corner."""
        worst = np.full(len(z), -np.inf)
        for r in self.corners(z):
            worst = np.maximum(worst, self.U.evaluate(np.hstack([z, r])))
        return worst + self.eps * np.sum(z * z, axis=1)

    def _failure_radius(self, d: np.ndarray, radii: int = 32, bisections: int = 6
                        ) -> np.ndarray:
        """Along each row of ``d`` (V(d) = 1), the smallest t ≤ √ρ found with the requirement
        failing at t·d (``radii`` steps, then bisections); where none fails, a number in
        [2√ρ, 3√ρ) that falls as the ray's largest violation/‖z‖² rises to 0, so that a
        search over directions that lowers it moves towards failures."""
        k = len(self.states)
        ts = math.sqrt(float(self.rho)) * np.arange(1, radii + 1) / radii
        grid = (d[:, None, :] * ts[None, :, None]).reshape(-1, k)
        v = self._violation(grid).reshape(len(d), radii)
        bad = v > 0
        near = -np.max(v / np.sum(grid * grid, axis=1).reshape(len(d), radii), axis=1)
        first = bad.argmax(axis=1)
        hi = np.where(bad.any(axis=1), ts[first], ts[-1] * (2 + near / (np.abs(near) + 1)))
        lo = np.where(first > 0, ts[np.maximum(first - 1, 0)], 0.0)
        for _ in range(bisections):
            live = bad.any(axis=1)
            if not live.any():
                break
            mid = (lo[live] + hi[live]) / 2
            fails = self._violation(d[live] * mid[:, None]) > 0
            hi[live] = np.where(fails, mid, hi[live])
            lo[live] = np.where(fails, lo[live], mid)
        return hi

    def sampled_level(self, directions: int = 2000, keep: int = 16, tries: int = 32,
                      rounds: int = 12, seed: int = 0) -> Fraction | None:
        """The lowest level found in {V ≤ ρ} where the program's requirement fails for some
        remainders in their sectors, or None: along ``directions`` random directions, then
        a random local search over the direction from the ``keep`` lowest that fail, or
        nearest to failing (``tries`` perturbations each, ``rounds`` times, the step shrinking
        by 0.7). In six states 20 000 uniform samples saw the first failure at 2.6× the level
        this finds. The failing states found are kept as ``failures``."""
        k = len(self.states)
        L = self._chol  # V(z) = ‖Lᵀz‖²: z = L⁻ᵀu has V = 1 for a unit u
        rng = np.random.default_rng(seed)

        def unit(u: np.ndarray) -> np.ndarray:
            return u / np.linalg.norm(u, axis=-1, keepdims=True)

        top = math.sqrt(float(self.rho))
        u = unit(rng.standard_normal((directions, k)))
        t = self._failure_radius(np.linalg.solve(L.T, u.T).T)
        order = np.argsort(t)[:keep]  # failing directions first, then the nearest to failing
        best_u, best_t = u[order], t[order]
        step = 0.3
        for _ in range(rounds):
            cand = unit(best_u[:, None, :] + step * rng.standard_normal((len(best_u), tries, k)))
            tc = self._failure_radius(np.linalg.solve(L.T, cand.reshape(-1, k).T).T
                                      ).reshape(len(best_u), tries)
            j = tc.argmin(axis=1)
            rows = np.arange(len(best_u))
            better = tc[rows, j] < best_t
            best_u[better] = cand[rows, j][better]
            best_t[better] = tc[rows, j][better]
            step *= 0.7
        found = np.vstack([u[t <= top], best_u[best_t <= top]])
        radius = np.concatenate([t[t <= top], best_t[best_t <= top]])
        self.failures = np.linalg.solve(L.T, found.T).T * radius[:, None]
        return Fraction(float(radius.min()) ** 2) if len(radius) else None

    def holds(self, solver: str) -> tuple[bool, str]:
        """Solve and validate the program (module docstring)."""
        sectors = [remainder_sector(e, self.names) for e in self.enclosures]
        on = SemialgebraicSet(self.names, [], [float(self.rho) - self.V] + sectors,
                              self.boxes, inequality_labels=["level"] + [
                                  f"sector of {e.term}" for e in self.enclosures])
        eps = self.eps
        z2 = sum((Polynomial.variable(s) ** 2 for s in self.states), Polynomial.zero())
        prog = SOSProgram()
        prog.add_nonneg(-self.U, on=on, vanish_at="origin", margin=eps * z2,
                        multiplier_degrees={"boxes": 0}, label="decrease on the piece")
        try:
            sol = prog.solve(solver=solver, fallback=False)  # Clarabel: ≈ 10 GB in 6 states
        except ProgramTooLargeError as err:
            return False, str(err)
        log.info("affine piece: %s in %.3g s", sol.solver, sum(sol.timings.values()))
        if not sol.validated:
            return False, (f"the program at ρ = {float(self.rho):.4g} was not validated "
                           f"({sol.status}: {sol.validation.reason if sol.validation else ''})")
        return True, f"ΔV ≤ −{eps / 2:.3g}‖z‖² on {{V ≤ {float(self.rho):.6g}}}"


def _setup(model: nn.Module, plant: Any, V: ExactPolynomial
           ) -> tuple[AffinePiece, list[list[Fraction]], list[list[Fraction]]] | str:
    if plant.parameters or plant.disturbances:
        return "the plant has parameters or disturbances"
    P = quadratic_matrix(V)
    Pinv = None if P is None else inverse(P)
    if Pinv is None:
        return "V is not a positive definite quadratic form"
    if not all(is_float(c) for _, c in V.terms):
        return "V's coefficients are not float64 numbers"
    piece = piece_or_reason(model, plant)
    return piece if isinstance(piece, str) else (piece, P, Pinv)


def _program(plant: Any, setup: tuple, V: ExactPolynomial, rho: Fraction) -> _Program | str:
    """The program at ρ, or why no level can hold (the dynamics are not polynomial on the
    piece, the fixed point is off the origin, V does not decrease at the linearisation)."""
    try:
        prog = _Program(plant, setup[0], V, setup[1], setup[2], rho)
    except (sp.PolynomialError, sp.polys.polyerrors.CoercionFailed):
        return "the dynamics on the piece are not polynomial after the Taylor enclosures"
    if prog.offset:
        return "the loop's fixed point on the piece is not exactly the origin"
    if not prog.rate > 0:
        return "V does not decrease at the linearisation"
    return prog


def piece_certificate(model: nn.Module, plant: Any, V: ExactPolynomial,
                      region_box: dict[str, tuple[float, float]], solver: str = "auto",
                      halvings: int = 4, steps: int = 2, time_limit: float | None = None
                      ) -> LocalCertificate | str:
    """The largest level ρ found at which the program of the module docstring holds for V,
    as a :class:`LocalCertificate` of kind ``"affine piece"``, or why there is none. The
    search starts at the largest level the piece and the box allow, or 7/8 of the lowest
    sampled failure of the requirement below it (:meth:`_Program.sampled_level`), halves at
    most ``halvings`` times on failure, then bisects ``steps`` times; no program is started
    after ``time_limit`` seconds (None: no limit), the best level so far is kept."""
    start = time.perf_counter()
    setup = _setup(model, plant, V)
    if isinstance(setup, str):
        return setup
    states = tuple(plant.states)
    exact_top, limit = _largest_level(setup[0], setup[2], region_box, states)
    top = Fraction(round_down(exact_top))  # float levels: piece_holds re-solves the same one
    prog = _program(plant, setup, V, top)
    if isinstance(prog, str):
        return prog
    cap = prog.sampled_level()
    rho, bad = (top, None) if cap is None else (Fraction(round_down(cap * 7 / 8)), cap)
    log.info("affine piece: largest level %.6g (%s), sampled cap %s", float(top), limit,
             "none" if cap is None else f"{float(cap):.6g}")
    why = ""

    def late() -> bool:
        return time_limit is not None and time.perf_counter() - start > time_limit

    def attempt(level: Fraction) -> bool:
        nonlocal why
        note(f"local certificate on the controller's affine piece, level {float(level):.4g}")
        got = prog if level == top else _program(plant, setup, V, level)
        ok, why = got.holds(solver)
        log.info("affine piece: ρ = %.6g: %s", float(level), why)
        return ok

    good = None
    for _ in range(halvings + 1):
        if attempt(rho):
            good = rho
            break
        bad, rho = rho, Fraction(round_down(rho / 2))
        if late():
            why += f"; the time limit (time_limit={time_limit} s) was reached"
            break
    if good is None:
        return why
    for _ in range(steps if bad is not None else 0):
        if late():
            log.info("affine piece: time limit reached, level %.6g kept", float(good))
            break
        mid = Fraction(round_down((good + bad) / 2))
        if attempt(mid):
            good = mid
        else:
            bad = mid
    gamma = float(good)
    half = _half_widths(setup[2], good)
    box = {s: (max(-h, region_box[s][0]), min(h, region_box[s][1]))
           for s, h in zip(states, half, strict=True)}
    return LocalCertificate(V, gamma, box, margin=0.0, kind=KIND)


def piece_holds(model: nn.Module, plant: Any, V: ExactPolynomial, gamma: float,
                region_box: dict[str, tuple[float, float]], solver: str = "auto"
                ) -> tuple[bool, str]:
    """Re-prove a local certificate of kind ``"affine piece"`` from the model and plant:
    γ inside the piece and the box, and the program solved again at γ and validated."""
    setup = _setup(model, plant, V)
    if isinstance(setup, str):
        return False, setup
    top, limit = _largest_level(setup[0], setup[2], region_box, tuple(plant.states))
    if not Fraction(gamma) <= top:
        return False, f"γ_loc = {gamma} exceeds the level {float(top):.6g} that {limit} allows"
    prog = _program(plant, setup, V, Fraction(gamma))
    return (False, prog) if isinstance(prog, str) else prog.holds(solver)
