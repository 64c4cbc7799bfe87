"""Rtanh, Rsig and IReLU against tanh, sigmoid and ReLU (paper, section "Rational Neural
Networks", Figs. RtanhCompare–IReLUDiff), and the sector constraints that analyses of tanh
and ReLU networks rely on (Fig. sectorconstraints).

The rational functions match their references only near the origin: Rtanh peaks at 1 at
x = 2 and decays to 0, Rsig peaks at 1 at x = 4 and tends to 1/2, IReLU tends to 2x - 1
and to -1. Rsig(x) = (1 + Rtanh(x/2)) / 2 just as sigmoid(x) = (1 + tanh(x/2)) / 2, so
the Rsig error is half the Rtanh error at x/2.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from certify.experiments.report import Row
from torch_ratnn.functional import irelu, rsig, rtanh

HALF_WIDTHS = (1.0, 2.0, 3.0)  # the intervals [-h, h] of the printed max |error|
TOLERANCE = 0.05  # "close": |error| <= TOLERANCE
NEAR = 5.0  # half-width of the comparison and error panels
SECTOR_RANGE = 3.0  # half-width of the sector figure

Array = np.ndarray


@dataclass(frozen=True)
class Comparison:
    """An activation, its reference, and where its far-field behaviour is drawn."""

    name: str
    reference: str
    fn: Callable[[torch.Tensor], torch.Tensor]
    ref: Callable[[torch.Tensor], torch.Tensor]
    asymptotes: tuple[tuple[str, Callable[[Array], Array]], ...]
    landmarks: tuple[tuple[float, float, str], ...]  # (x, y, label)
    far: float  # half-width of the far-field panel
    figures: str  # the paper's figures of this comparison

    @property
    def slug(self) -> str:
        return f"{self.name}_vs_{self.reference}".lower()

    def error(self, x: Array) -> Array:
        """``fn(x) - ref(x)`` in float64."""
        t = torch.from_numpy(np.asarray(x, dtype=np.float64))
        return (self.fn(t) - self.ref(t)).numpy()

    def max_errors(self, half_widths: tuple[float, ...] = HALF_WIDTHS) -> list[float]:
        """max |error| on each [-h, h], on a grid with spacing 1e-4 that contains ±h."""
        return [
            float(np.abs(self.error(np.linspace(-h, h, int(2e4 * h) + 1))).max())
            for h in half_widths
        ]

    def close_radius(self, tol: float = TOLERANCE, step: float = 1e-3) -> float:
        """The largest r (to ``step``) with |error| <= tol on all of [-r, r]."""
        r = np.arange(0.0, 100.0, step)
        bad = (np.abs(self.error(r)) > tol) | (np.abs(self.error(-r)) > tol)
        return float(r[np.argmax(bad)] - step) if bad.any() else float(r[-1])


def _nan_where(mask: Array, y: Array) -> Array:
    return np.where(mask, y, np.nan)


COMPARISONS = (
    Comparison(
        "Rtanh",
        "tanh",
        rtanh,
        torch.tanh,
        asymptotes=(("0 as |x| → ∞", np.zeros_like),),
        landmarks=((2.0, 1.0, "max 1 at x = 2"), (-2.0, -1.0, "min −1 at x = −2")),
        far=30.0,
        figures="Figs. RtanhCompare, RtanhDiff",
    ),
    Comparison(
        "Rsig",
        "sigmoid",
        rsig,
        torch.sigmoid,
        asymptotes=(("1/2 as |x| → ∞", lambda x: np.full_like(x, 0.5)),),
        landmarks=((4.0, 1.0, "max 1 at x = 4"), (-4.0, 0.0, "min 0 at x = −4")),
        far=40.0,
        figures="Figs. RsigCompare, RsigDiff",
    ),
    Comparison(
        "IReLU",
        "ReLU",
        irelu,
        torch.relu,
        asymptotes=(
            ("2x − 1 as x → ∞", lambda x: _nan_where(x > 0, 2 * x - 1)),
            ("−1 as x → −∞", lambda x: _nan_where(x < 0, -np.ones_like(x))),
        ),
        landmarks=((0.0, 0.0, "IReLU(0) = 0"),),
        far=10.0,
        figures="Figs. IReLUCompare, IReLUDiff",
    ),
)


def plot_comparison(c: Comparison, axes: tuple[Axes, Axes, Axes]) -> None:
    """Draw the comparison, the error (close band shaded) and the far field on three axes."""
    ax_cmp, ax_err, ax_far = axes
    x = np.linspace(-NEAR, NEAR, 2001)
    t = torch.from_numpy(x)
    ax_cmp.plot(x, c.fn(t).numpy(), label=c.name)
    ax_cmp.plot(x, c.ref(t).numpy(), "--", label=c.reference)
    ax_cmp.set_title(f"{c.name}(x) and {c.reference}(x)")

    r = c.close_radius()
    ax_err.plot(x, c.error(x), color="C3")
    ax_err.axvspan(-r, r, color="C2", alpha=0.15, label=f"|error| ≤ {TOLERANCE} for |x| ≤ {r:.2f}")
    ax_err.axhline(0.0, color="k", lw=0.5)
    ax_err.set_xlim(-NEAR, NEAR)
    ax_err.set_title(f"error {c.name}(x) − {c.reference}(x)")

    x = np.linspace(-c.far, c.far, 4001)
    t = torch.from_numpy(x)
    for label, line in c.asymptotes:
        ax_far.plot(x, line(x), color="gray", lw=4, alpha=0.35, label=label)
    ax_far.plot(x, c.fn(t).numpy(), label=c.name)
    ax_far.plot(x, c.ref(t).numpy(), "--", label=c.reference)
    for px, py, label in c.landmarks:
        ax_far.plot(px, py, "ko", ms=4)
        ax_far.annotate(label, (px, py), textcoords="offset points", xytext=(6, 6), fontsize=8)
    ax_far.margins(y=0.12)
    ax_far.set_title("far field: where they differ")

    for ax in axes:
        ax.set_xlabel("x")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)


def summary(comparisons: tuple[Comparison, ...] = COMPARISONS) -> str:
    """The printed table: max |error| on each [-h, h] and the radius where they are close."""
    head = "".join(f"[-{h:g}, {h:g}]".ljust(11) for h in HALF_WIDTHS)
    lines = [f"{'max |error| on':<18}{head}|error| <= {TOLERANCE} for"]
    for c in comparisons:
        cells = "".join(f"{e:<11.4g}" for e in c.max_errors())
        lines.append(f"{c.name + ' - ' + c.reference:<18}{cells}|x| <= {c.close_radius():.3f}")
    return "\n".join(lines)


def plot_sectors(axes: tuple[Axes, Axes], m: float = SECTOR_RANGE) -> None:
    """Fig. sectorconstraints: ReLU and tanh inside the sector [0, 1] (``0 ≤ φ(v)/v ≤ 1``),
    the constraint of the loop-transformation analyses the paper compares with; for tanh
    also the tighter local sector ``[tanh(m)/m, 1]`` that holds only on ``|v| ≤ m``."""
    v = np.linspace(-m, m, 801)
    t = torch.from_numpy(v)
    for ax, name, phi in ((axes[0], "ReLU", torch.relu), (axes[1], "tanh", torch.tanh)):
        ax.fill_between(v, 0.0 * v, v, color="C0", alpha=0.15, label="sector [0, 1]")
        ax.plot(v, v, color="C0", lw=0.8)
        ax.axhline(0.0, color="C0", lw=0.8)
        ax.plot(v, phi(t).numpy(), color="k", lw=2, label=name)
        ax.set_title(f"{name} in the sector [0, 1]")
    a = sector_slope(m)
    axes[1].plot(v, a * v, "--", color="C3", label=f"local sector [{a:.3f}, 1] on |v| ≤ {m:g}")
    for ax in axes:
        ax.set_xlabel("v")
        ax.set_ylabel("φ(v)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")


def sector_slope(m: float) -> float:
    """The lower sector slope ``tanh(m)/m`` of tanh on ``|v| ≤ m`` (``tanh(v)/v`` decreases
    in ``|v|``)."""
    return float(np.tanh(m) / m)


def run(out: Path, quick: bool = False) -> list[Row]:
    """One PNG per activation and the sector figure into ``out``; one row per figure."""
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for c in COMPARISONS:
        start = time.perf_counter()
        fig = Figure(figsize=(15, 4.2), layout="constrained")
        plot_comparison(c, tuple(fig.subplots(1, 3)))
        fig.savefig(out / f"{c.slug}.png", dpi=110)
        errors = ", ".join(f"{e:.4g}" for e in c.max_errors())
        rows.append(Row(
            "activations", f"max |{c.name} − {c.reference}| on [−1, 1], [−2, 2], [−3, 3]",
            c.figures, errors, "no certificate", time.perf_counter() - start,
            figure=f"{c.slug}.png",
            note=f"|error| ≤ {TOLERANCE} for |x| ≤ {c.close_radius():.3f}"))
    start = time.perf_counter()
    fig = Figure(figsize=(10, 4.2), layout="constrained")
    plot_sectors(tuple(fig.subplots(1, 2)))
    fig.savefig(out / "sector_constraints.png", dpi=110)
    rows.append(Row(
        "activations", "sector constraints of ReLU and tanh", "Fig. sectorconstraints: [0, 1]",
        f"[0, 1]; on |v| ≤ {SECTOR_RANGE:g}: [{sector_slope(SECTOR_RANGE):.4f}, 1] for tanh",
        "no certificate", time.perf_counter() - start, figure="sector_constraints.png",
        note="Rtanh and Rsig need no sector: one equality each (eq. rtanheq)"))
    return rows
