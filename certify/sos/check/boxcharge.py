"""Residuals charged on a box (docs/sos.md, "The rigour argument": bounded sets).

A Positivstellensatz constraint (:meth:`SOSProgram.add_nonneg`, eq. (psatz)) claims
``e >= 0`` on ``S = {g_i >= 0, h_j = 0} ∩ B`` with ``B`` the set's box. The program holds

    e − margin − Σ_i s_i g_i + Σ_j t_j h_j = p = Σ_k m_kᵀ Q_k m_k + r.

When the Weyl check of :mod:`certify.sos.check.core` cannot absorb the residual ``r`` (terms
outside ``𝔹+𝔹``, a Gram eigenvalue deficit), we bound everything on ``B`` instead. With
``λ_k = λ̂_min(Q_k) − e_k`` a rigorous lower bound of ``λ_min(Q_k)`` and ``M_α = max_B |x^α|``
(exact rationals, from the box ends):

* ``m_kᵀ Q_k m_k >= min(0, λ_k) Σ_β x^{2β} >= −|λ_k⁻| Σ_β M_{2β}``;
* ``r(x) >= (r̂_0 − δ_0) − Σ_{α≠0} (|r̂_α| + δ_α) M_α`` (``δ`` the rounding bounds);
* a multiplier ``s_i`` that is not proved SOS has ``s_i >= −D_i`` on ``B`` (the same two
  bounds), so ``s_i g_i >= −D_i G_i`` on ``S`` with ``G_i = Σ_α |g_α| M_α >= max_B g_i``.

So ``e(x) >= margin(x) + L`` on ``S``, ``L`` the sum of these bounds; ``L >= 0`` proves the
claim. A ``margin = Σ_v ε_v v²`` (declared with ``add_nonneg(..., margin=...)``, e.g. the
strict decrease ``ε‖z‖²`` of a Lyapunov condition) absorbs a term ``w x^α`` with at least
two margin variables in ``α = e_u + e_v + α'`` instead: ``|x^α| <= (u² + v²)/2 · M_{α'}``.
The claim proved is then ``e >= (1 − θ) margin`` on ``S`` with ``θ = max_v c_v/ε_v <= 1/2``
(``c_v`` the charge on ``v²``); ``θ`` is recorded.

A shortfall ``−L > 0`` of a bound program is paid by :func:`pay`: a scalar ``u`` of the
objective that enters every SOS constraint only through its constant term (``u − f(x) >= 0``)
moves by ``Δ`` with ``a·Δ >= −L``; everything is checked again at the moved values, and the
validated bound is the objective there (slightly looser than the solver's)."""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np

from certify.errors import DegreeError
from certify.sos.check.rational import up

EPS = float(np.finfo(np.float64).eps)
MARGIN_SHARE = Fraction(1, 2)  # at most this share of the margin may pay residuals


@dataclass
class PsatzInfo:
    """What the box argument needs of one ``add_nonneg`` constraint."""

    boxes: dict[str, tuple[float, float]]
    inequalities: list[Any]  # g_i (Polynomial)
    multipliers: list[Any]  # s_i (PolyExpr of sos_poly constraints)
    margin: dict[str, Fraction] = field(default_factory=dict)  # v → ε_v


@dataclass
class Charge:
    """The box argument for one constraint: ``lower`` is ``L`` (``>= 0`` proves it),
    ``margin_used`` is ``θ``, ``charged`` the total amount charged."""

    applicable: bool
    lower: Fraction
    margin_used: float
    charged: float
    why: str

    @property
    def proved(self) -> bool:
        return self.applicable and self.lower >= 0 and self.margin_used <= MARGIN_SHARE

    @property
    def shortfall(self) -> Fraction:
        return max(Fraction(0), -self.lower)


def margin_terms(margin: Any) -> tuple[Any, dict[str, Fraction]]:
    """Check ``margin = Σ_v ε_v v²`` (finite ``ε_v > 0``); returns it as a Polynomial and
    ``{v: ε_v}``. Raises :class:`~certify.errors.DegreeError` for any other form."""
    from certify.poly.polynomial import Polynomial

    if margin is None:
        return None, {}
    p = margin if isinstance(margin, Polynomial) else Polynomial.from_sympy(margin)
    out = {}
    for e, c in zip(p.exponents, p.coeffs, strict=True):
        nz = np.flatnonzero(e)
        if len(nz) != 1 or e[nz[0]] != 2 or not (np.isfinite(c) and c > 0):
            raise DegreeError(f"margin must be Σ ε_v v² with ε_v > 0 (e.g. 1e-6*(x**2 + y**2)), "
                              f"got {p!r}")
        out[p.vars[nz[0]]] = Fraction(float(c))
    return p, out


def psatz_info(boxes: Any, gs, multipliers, margin: dict[str, Fraction]) -> PsatzInfo:
    """What the box argument needs of one ``add_nonneg`` constraint (``boxes``: name →
    ``(lo, hi)`` of its set)."""
    boxes = {str(v): (float(b[0]), float(b[1])) for v, b in dict(boxes or {}).items()}
    return PsatzInfo(boxes, list(gs), list(multipliers), dict(margin))


class _Box:
    def __init__(self, boxes: dict[str, tuple[float, float]]) -> None:
        self.m = {v: Fraction(max(abs(lo), abs(hi))) for v, (lo, hi) in boxes.items()
                  if np.isfinite(lo) and np.isfinite(hi)}

    def max_abs(self, vars, alpha) -> Fraction | None:
        """``max_B |x^α|``, or None when ``α`` uses a variable without a finite box."""
        out = Fraction(1)
        for k in np.flatnonzero(alpha).tolist():
            b = self.m.get(vars[k])
            if b is None:
                return None
            out *= b ** int(alpha[k])
        return out


def _masses(chk, blocks, scale: Fraction = Fraction(1)):
    """Constant part and the negative mass ``[(vars, α, w)]`` of a failed check."""
    res = chk.residual
    const = Fraction(0)
    mass = []
    zero = ~res.exps.any(axis=1)
    for t in range(len(res.r)):
        r, d = Fraction(float(res.r[t])), Fraction(float(res.delta[t]))
        if zero[t]:
            const += r - d
        else:
            mass.append((res.vars, res.exps[t], (abs(r) + d) * scale))
    for b, bc in zip(blocks, chk.blocks, strict=True):
        lam = Fraction(bc.min_eig) - Fraction(bc.eig_error)
        if lam < 0:
            for beta in b.basis:
                mass.append((b.vars, 2 * beta, -lam * scale))
    return const * scale, mass


def _charge(info: PsatzInfo, chk, blocks, mults) -> Charge:
    box = _Box(info.boxes)
    const, mass = Fraction(0), []
    if not chk.ok:
        if chk.residual is None:
            return Charge(False, Fraction(0), 0.0, 0.0, "no Gram basis to charge")
        const, mass = _masses(chk, blocks)
    for mchk, mblocks, g in mults:
        if mchk.residual is None:
            return Charge(False, Fraction(0), 0.0, 0.0, "a multiplier has no Gram basis")
        gmax = Fraction(0)
        for e, c in zip(g.exponents, g.coeffs, strict=True):
            m = box.max_abs(g.vars, e)
            if m is None:
                return Charge(False, Fraction(0), 0.0, 0.0,
                              "a multiplied inequality uses an unboxed variable")
            gmax += abs(Fraction(float(c))) * m
        c0, ms = _masses(mchk, mblocks, gmax)
        const += min(Fraction(0), c0)
        mass += ms
    box_charge = Fraction(0)
    on_margin: dict[str, Fraction] = {}
    for vars, alpha, w in mass:
        if not w:
            continue
        mv = [k for k in np.flatnonzero(alpha).tolist() if vars[k] in info.margin]
        if sum(int(alpha[k]) for k in mv) >= 2:
            i = mv[0]
            j = i if alpha[i] >= 2 else mv[1]
            rest = alpha.copy()
            rest[i] -= 1
            rest[j] -= 1
            m = box.max_abs(vars, rest)
            if m is not None:
                for v in (vars[i], vars[j]):
                    on_margin[v] = on_margin.get(v, Fraction(0)) + w * m / 2
                continue
        m = box.max_abs(vars, alpha)
        if m is None:
            bad = [vars[k] for k in np.flatnonzero(alpha) if vars[k] not in box.m]
            return Charge(False, Fraction(0), 0.0, 0.0,
                          f"a residual term uses {bad[0]!r}, which has no finite box")
        box_charge += w * m
    theta = max((c / info.margin[v] for v, c in on_margin.items()), default=Fraction(0))
    lower = const - box_charge
    charged = up(box_charge + sum(on_margin.values(), Fraction(0)))
    why = (f"box charge {float(box_charge):.3g}, constant {float(const):.3g}, margin share "
           f"{float(theta):.3g}")
    return Charge(True, lower, up(theta), charged, why)


def charge_all(prog, checks, y) -> float:
    """Try the box argument on every ``add_nonneg`` constraint that (or whose multiplier)
    failed; mark what it proves. Returns the total amount charged on proved ones."""
    where = {id(con.expr): i for i, con in enumerate(prog.sos)}
    total = 0.0
    for i, con in enumerate(prog.sos):
        info = getattr(con, "psatz", None)
        if info is None:
            continue
        idx = [where.get(id(s)) for s in info.multipliers]
        failing = [(j, g) for j, g in zip(idx, info.inequalities, strict=True)
                   if j is not None and not checks[j].ok]
        if checks[i].ok and not failing:
            continue
        mults = [(checks[j], [prog.blocks[k] for k in prog.sos[j].blocks], g)
                 for j, g in failing]
        ch = _charge(info, checks[i], [prog.blocks[k] for k in con.blocks], mults)
        checks[i].charge = ch
        for j, _ in failing:
            checks[j].charged_in = con.label
        if not ch.proved:
            checks[i].ok = False
            checks[i].reason += f"; box argument: {ch.why}" + (
                f", short by {float(ch.shortfall):.3g}" if ch.applicable else "")
            continue
        total += ch.charged
        for j, _ in failing:
            checks[j].ok, checks[j].method = True, f"box-charge (in {con.label})"
            checks[j].reason = f"deficit charged in {con.label}"
        checks[i].ok = True
        checks[i].method = "box-charge" if checks[i].method == "float" else \
            f"{checks[i].method}+box-charge"
        checks[i].reason = f"proved on the box: {ch.why}"
    return total


def pay(prog, y: np.ndarray, v) -> tuple[np.ndarray | None, str]:
    """Decision values at which every box shortfall of ``v`` is paid by moving one scalar of
    the objective (module docstring), or ``(None, why)``."""
    bad = [(i, c) for i, c in enumerate(v.sos) if not c.ok and c.charged_in is None]
    if not bad or v.linear or prog.objective is None:
        return None, ""
    if any(c.charge is None or not c.charge.applicable or c.charge.margin_used > MARGIN_SHARE
           for _, c in bad):
        return None, ""
    gram = np.zeros(1 + prog.space.n, dtype=bool)
    for b in prog.blocks:
        gram[b.index + 1] = True
    plain = set()
    from certify.sos.check.records import linear_rows

    for kind, m in linear_rows(prog):
        if kind != "inequality":
            plain.update(m.tocsr().indices.tolist())
    obj = prog.objective.tocsr()
    for j in obj.indices.tolist():
        if j == 0 or gram[j] or j in plain:
            continue
        need, sign = Fraction(0), 0
        for i, con in enumerate(prog.sos):
            m = con.expr.matrix.tocsc()
            if j >= m.shape[1]:
                a = 0.0
            else:
                col = m[:, j]
                rows = col.nonzero()[0]
                if len(rows) and con.expr.exponents[rows].any():
                    break  # enters a non-constant term
                a = float(col.sum())
            c = v.sos[i]
            short = c.charge.shortfall if not c.ok and c.charged_in is None else Fraction(0)
            if short:
                s = int(np.sign(a))
                if s == 0 or (sign and s != sign):
                    break
                sign = s
                need = max(need, short / abs(Fraction(a)))
        else:
            if not sign:
                continue
            # slack: the re-check's own rounding must not leave it a few ulps short
            step = float(need) * (1 + 2.0**-20) + 256 * EPS * (1 + abs(float(y[j - 1])))
            y2 = np.array(y, dtype=np.float64, copy=True)
            y2[j - 1] += sign * step
            return y2, f"shortfall paid by moving y[{j - 1}] by {sign * step:.3g}"
    return None, "box shortfall: no objective scalar enters only constant terms"
