"""The records of a check (:mod:`certify.sos.check.core`): per Gram block, per SOS
constraint and per solution, and the exact decision of the program's linear rows."""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np

__all__ = ["BlockCheck", "Residual", "SOSCheck", "Validation", "linear_rows", "failing_rows",
           "linear_failures"]


@dataclass
class BlockCheck:
    size: int
    min_eig: float
    eig_error: float
    residual_norm: float
    margin: float  # min_eig − eig_error − residual_norm; >= 0 proves the block


@dataclass
class Residual:
    """``r = p − Σ m_kᵀ Q_k m_k`` per monomial (``exps`` over ``vars``): computed ``r`` and
    rounding bounds ``delta`` (``|r_exact − r| <= delta``)."""

    vars: tuple[str, ...]
    exps: np.ndarray
    r: np.ndarray
    delta: np.ndarray


@dataclass
class SOSCheck:
    """The record of one SOS constraint's check."""

    label: str
    ok: bool
    reason: str
    residual_max: float  # max |r_α| (computed)
    outside_max: float  # max |r_α| over monomials outside ∪(𝔹+𝔹)
    blocks: list[BlockCheck] = field(default_factory=list, repr=False)
    method: str = "float"  # "float" (Weyl bound above) or "exact" (rational, see exact.py);
    # prefixed "exact-support" when checked at the repaired y' of certify/sos/support.py;
    # "box-charge" when the residual is charged on a box (certify/sos/boxcharge.py)
    support_ok: bool = True  # False: a coefficient outside ∪(𝔹+𝔹) is not exactly zero
    charge: Any = None  # a boxcharge.Charge when the box argument was tried
    charged_in: str | None = None  # a multiplier: the label of the constraint charging it
    residual: Residual | None = field(default=None, repr=False)

    @property
    def min_margin(self) -> float:
        return min((b.margin for b in self.blocks), default=0.0)


@dataclass
class Validation:
    """All checks of one solution. ``ok`` iff every SOS constraint is proved and every
    linear constraint holds exactly.

    ``y``: the decision values checked, when a repair moved them; ``exact_y``: exact
    rational decision values of a whole-program certificate (then they are the
    certificate). ``argument`` names what proved it; ``charged`` is the total amount the
    box argument charged (0 when none)."""

    ok: bool
    reason: str
    sos: list[SOSCheck]
    linear_violation: float = 0.0  # largest float violation of a linear row (information)
    linear: list[str] = field(default_factory=list)  # the rows that fail, exactly checked
    y: np.ndarray | None = None
    exact_y: list[Fraction] | None = None
    argument: str = "Weyl"
    charged: float = 0.0

    @property
    def linear_ok(self) -> bool:
        return not self.linear

    def __repr__(self) -> str:
        bad = [c for c in self.sos if not c.ok]
        lines = [f"Validation(ok={self.ok}, argument={self.argument!r}, "
                 f"{len(self.sos) - len(bad)}/{len(self.sos)} SOS proved, "
                 f"charged={self.charged:.3g}, reason={_short(self.reason)!r})"]
        for c in (bad or self.sos)[:3]:
            lines.append(f"  {c.label}: ok={c.ok} margin={c.min_margin:.3g} "
                         f"residual={c.residual_max:.3g} ({c.method}) {_short(c.reason)}")
        if len(bad or self.sos) > 3:
            lines.append(f"  ... {len(bad or self.sos) - 3} more")
        return "\n".join(lines)


def _short(s: str, n: int = 160) -> str:
    return s if len(s) <= n else s[: n - 3] + "..."


def linear_rows(prog):
    """``(kind, matrix)`` for every linear row block: ``"inequality"`` rows ``>= 0``,
    ``"identity"``/``"equality"`` rows ``== 0``."""
    out = [("inequality", m) for m in prog.ineq_rows.rows]
    out += [("identity", e.matrix) for e in prog.identities]
    out += [("equality", m) for m in prog.linear_eq_rows]
    return out


def failing_rows(prog, y) -> tuple[float, list[tuple[str, Any, int, Fraction]]]:
    """The linear rows that fail at ``y``, decided exactly: ``(kind, matrix, row, exact
    value)``; ``kind`` ``"nonneg"`` marks a scalar declared ``>= 0`` (matrix: its index).
    Also the largest float violation. A row whose float value clears its rounding bound is
    decided by it; every other row is evaluated in exact rationals."""
    from certify.sos.check.rational import certain_sign, row_values

    worst, out = 0.0, []
    for kind, m in linear_rows(prog):
        v, d = certain_sign(m, y)
        if kind == "inequality":
            worst = max(worst, float(np.maximum(-v, 0.0).max(initial=0.0)))
            unsure = np.flatnonzero(v <= d)
            vals = row_values(m, y, unsure.tolist())
            out += [(kind, m, int(t), q) for t, q in zip(unsure, vals, strict=True) if q < 0]
        else:
            worst = max(worst, float(np.abs(v).max(initial=0.0)))
            out += [(kind, m, int(t), Fraction(float(v[t]))) for t in np.flatnonzero(
                np.abs(v) > d)]
            unsure = np.flatnonzero(np.abs(v) <= d)
            vals = row_values(m, y, unsure.tolist())
            out += [(kind, m, int(t), q) for t, q in zip(unsure, vals, strict=True) if q != 0]
    for idx in prog.nonneg:
        neg = idx[y[idx] < 0]
        worst = max(worst, float(-y[neg].min(initial=0.0)))
        out += [("nonneg", int(j), 0, Fraction(float(y[j]))) for j in neg]
    return worst, out


def linear_failures(prog, y) -> tuple[float, list[str]]:
    """Largest float violation and a description of each failing linear row."""
    worst, rows = failing_rows(prog, y)
    return worst, [f"{kind} row {t}: {float(q):.3g}" if kind != "nonneg" else
                   f"scalar y[{m}] = {float(q):.3g} < 0" for kind, m, t, q in rows]
