"""``Certificate``: what :func:`certify.certify` proves about a neural feedback loop — a
Lyapunov function V (Prop. nflstability) and, for ``task="roa"``, the level set
{V ≤ γ} proved inside the region of attraction (eq. (sosroa)) — with the solves behind it,
a simulation check, a plot, and a JSON file (:meth:`Certificate.save`, :func:`read`).

The file (``format`` "certify.certificate", ``version`` 1) is a dict: V in the proof's
centred coordinates and in user coordinates, each coefficient an exact rational
``"p/q"`` (the float64 number the proof used, exactly); γ, the box and the region; the
options of the call; the plant and the controller as descriptions with SHA-256
fingerprints; the library versions; the validation record of every solve; and an
optional ``proof`` entry. Readers ignore keys they do not know, so later versions may
add entries.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import platform
from dataclasses import dataclass, field
from fractions import Fraction
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from certify.errors import InvalidParameterError
from certify.poly.polynomial import Polynomial
from certify.poly.rounding import is_float
from certify.roa.diagnosis import Diagnosis, diagnose
from certify.sets.semialgebraic import SemialgebraicSet

__all__ = ["Certificate", "read", "FORMAT", "VERSION"]

FORMAT, VERSION = "certify.certificate", 1

log = logging.getLogger(__name__)


@dataclass
class Certificate:
    """``certified`` is True only when every SOS constraint behind the claim was validated
    (``solutions[k].validated``); ``reason`` says why not otherwise. ``V`` is over the
    model's ``states`` (user states, plus sin/cos states when the plant was recast);
    :meth:`lyapunov` evaluates it at user states. ``box`` is the box of user states on which
    the network was exported and the decrease was proved; ``gamma`` (``task="roa"``) is the
    certified level: {V ≤ γ} lies in ``box`` and in ``region`` and is a region of attraction
    (a region with equalities is refused, so the claimed set is full-dimensional).
    """

    certified: bool
    reason: str
    task: str
    V: Polynomial | None
    gamma: float | None
    states: tuple[str, ...]
    region: SemialgebraicSet | None
    solutions: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    plant: Any = None
    controller: nn.Module | None = None
    area: float | None = None
    volume: float | None = None
    box: dict[str, tuple[float, float]] = field(default_factory=dict)
    model: Any = None
    details: dict[str, Any] = field(default_factory=dict)
    diagnosis: Diagnosis | None = None
    proof: Any = None
    """A refined region of attraction's proof (:class:`certify.roa.refine.proof.
    RefinementProof`), re-checked by :meth:`verify`; None for single-program certificates."""

    def explain(self, n: int = 2000, seed: int = 0) -> Diagnosis:
        """Why the certificate was refused: the failed condition, a counterexample state and
        what to try next (:func:`certify.roa.diagnosis.diagnose`; kept in ``diagnosis``)."""
        if self.diagnosis is None:
            self.diagnosis = diagnose(self, n, seed)
        return self.diagnosis

    def verify(self) -> bool:
        """Re-check a refinement proof from scratch (every cell bounded again, the local
        certificate re-derived) and that the claim {V ≤ γ} ∩ box is the proof's; the reason
        goes to ``details["verify"]``."""
        if self.proof is None:
            raise ValueError("only refined certificates carry a proof to re-check "
                             "(method='refine')")
        if self.plant is None or self.controller is None:
            raise InvalidParameterError(
                "verify() re-checks the proof on the loop, which a certificate read without "
                "its plant and controller does not have: certify.load(path, plant=..., "
                "controller=...)")
        ok, why = self.proof.verify(self.controller, self.plant)
        p = self.proof
        if ok and (self.gamma != p.gamma or self.V != p.polynomial() or
                   self.box != p.region_box):
            ok, why = False, ("the certificate's claim (V, γ, box) is not the proof's: "
                              f"γ = {self.gamma} against the proof's {p.gamma}")
        self.details["verify"] = why
        return ok

    # ------------------------------------------------------------ the certified set
    def lyapunov(self, z: Any) -> np.ndarray:
        """V at user states ``z`` (N, n) (lifted to sin/cos states where recast)."""
        if self.V is None:
            raise ValueError(f"no Lyapunov function: {self.reason}")
        if self.model is None:
            if tuple(self.states) != tuple(self.box):
                raise ValueError("V is over recast states; read the certificate with its "
                                 "plant (certify.load(path, plant=...)) to evaluate it")
            zs = np.atleast_2d(np.asarray(z, dtype=np.float64))
            cols = {v: zs[:, i] for i, v in enumerate(self.states)}
            return np.asarray(self.V.evaluate({v: cols[v] for v in self.V.vars}), dtype=float)
        zs = self.model.lift(z)
        cols = {v: zs[:, i] for i, v in enumerate(self.model.states)}
        return np.asarray(self.V.evaluate({v: cols[v] for v in self.V.vars}), dtype=float) \
            if self.V.vars else np.full(len(zs), float(self.V.coeffs.sum()))

    def contains(self, z: Any) -> np.ndarray:
        """Boolean (N,): the user states ``z`` lie in the certified set {V ≤ γ} ∩ box ∩
        region, exactly the set the proof covers (:mod:`certify.roa.obligations`)."""
        if self.gamma is None:
            raise ValueError("no certified level set (task='stability' or not certified): "
                             f"{self.reason}")
        z = np.atleast_2d(np.asarray(z, dtype=np.float64))
        lo = np.array([self.box[s][0] for s in self.box])
        hi = np.array([self.box[s][1] for s in self.box])
        inside = np.all((z >= lo) & (z <= hi), axis=1)
        if self.region is not None:
            cols = {s: z[:, i] for i, s in enumerate(self.box)}
            for g in self.region.inequalities:
                inside &= np.asarray(g.evaluate({v: cols[v] for v in g.vars}) if g.vars
                                     else np.full(len(z), float(g.coeffs.sum())), float) >= 0
        return inside & (self.lyapunov(z) <= self.gamma)

    def sample(self, n: int, seed: int = 0, max_draws: int = 100_000_000) -> np.ndarray:
        """``n`` states drawn uniformly from the certified set: rejection from the box, in
        batches sized by the acceptance so far (a set of 10⁻⁵ of a six-state box takes
        ~10⁸ draws for 1000 states); fewer than ``n`` only when ``max_draws`` runs out
        (logged as a warning)."""
        rng = np.random.default_rng(seed)
        lo = np.array([self.box[s][0] for s in self.box])
        hi = np.array([self.box[s][1] for s in self.box])
        out: list[np.ndarray] = []
        got = drawn = 0
        batch = max(4 * n, 1000)
        while got < n and drawn < max_draws:
            size = min(batch, max_draws - drawn, 2_000_000)
            z = rng.uniform(lo, hi, (size, len(lo)))
            drawn += size
            z = z[self.contains(z)]
            out.append(z)
            got += len(z)
            batch = int(1.25 * (n - got) * drawn / got) + 1000 if got else 10 * batch
        if got < n:
            log.warning("sample: %d of %d states of the certified set in %d draws from the box",
                        got, n, drawn)
        return np.concatenate(out)[:n]

    def check(self, n: int = 10_000, steps: int | None = None, seed: int = 0,
              tol: float = 1e-3, dt: float | None = None) -> np.ndarray:
        """Simulate the closed loop from ``n`` samples of the certified set and return the
        initial states whose trajectories do not end within ``tol`` of the equilibrium or
        leave the certified set's box (an empty array when none). Continuous time: RK4 with
        step ``dt`` (default the plant's, else 0.01)."""
        z0 = self.sample(n, seed)
        if len(z0) == 0:
            return z0
        steps = steps or (2000 if self.plant.time == "continuous" else 1000)
        tr = self.plant.simulate(self.controller, torch.as_tensor(z0), steps, dt=dt)
        eq = torch.tensor([self.plant.equilibrium[s] for s in self.plant.states],
                          dtype=torch.float64)
        lo = torch.tensor([self.box[s][0] for s in self.plant.states], dtype=torch.float64)
        hi = torch.tensor([self.box[s][1] for s in self.plant.states], dtype=torch.float64)
        left = ((tr < lo) | (tr > hi)).any(dim=2).any(dim=1)
        far = (tr[:, -1] - eq).abs().max(dim=1).values > tol
        bad = (left | far | ~torch.isfinite(tr).all(dim=2).all(dim=1)).numpy()
        return z0[bad]

    def estimate_size(self, n: int = 200_000, seed: int = 0) -> float:
        """Monte Carlo estimate of the area (2 states) or volume of the certified set."""
        rng = np.random.default_rng(seed)
        lo = np.array([self.box[s][0] for s in self.box])
        hi = np.array([self.box[s][1] for s in self.box])
        z = rng.uniform(lo, hi, (n, len(lo)))
        return float(np.prod(hi - lo) * self.contains(z).mean())

    # ------------------------------------------------------------ pictures
    def plot(self, ax: Any = None, trajectories: int = 20, steps: int | None = None,
             grid: int = 300, seed: int = 0, label: str | None = None) -> Any:
        """The certified set {V ≤ γ} (black) over simulated trajectories (blue) in the plane
        of the first two user states; for a 1-state plant, the trajectories over time and
        the certified interval as a shaded band. Returns the axes."""
        import matplotlib.pyplot as plt

        if ax is None:
            _, ax = plt.subplots(figsize=(5, 4))
        s = self.plant.states
        lo = np.array([self.box[v][0] for v in s])
        hi = np.array([self.box[v][1] for v in s])
        tr = None
        if trajectories and self.controller is not None:
            rng = np.random.default_rng(seed)
            z0 = rng.uniform(lo, hi, (trajectories, len(s)))
            steps = steps or (300 if self.plant.time == "continuous" else 200)
            tr = self.plant.simulate(self.controller, torch.as_tensor(z0), steps).numpy()
        if len(s) == 1:
            return self._plot_interval(ax, tr, lo[0], hi[0], grid, label)
        handles = self.proof.plot_cells(ax) if self.proof is not None and len(s) == 2 else []
        if tr is not None:
            for t in tr:
                ax.plot(t[:, 0], t[:, 1], color="tab:blue", lw=0.7, alpha=0.6)
        if handles:
            self._plot_true(ax, lo, hi, grid=min(grid, 60))
        if self.gamma is not None and len(s) == 2:
            a = np.linspace(lo[0], hi[0], grid)
            b = np.linspace(lo[1], hi[1], grid)
            aa, bb = np.meshgrid(a, b)
            vals = self.lyapunov(np.column_stack([aa.ravel(), bb.ravel()])).reshape(aa.shape)
            ax.contour(aa, bb, vals, levels=[self.gamma], colors="black", linewidths=1.5)
            size = "" if self.area is None else f", area {self.area:.3g}"
            ax.plot([], [], color="black", label=label or f"{{V ≤ γ}}{size}")
            ax.legend(handles=ax.get_legend_handles_labels()[0] + handles, loc="upper right",
                      fontsize=7)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_xlabel(s[0])
        ax.set_ylabel(s[1])
        ax.set_title(f"{self.task}: {'certified' if self.certified else 'not certified'}")
        return ax

    def _plot_true(self, ax: Any, lo: np.ndarray, hi: np.ndarray, grid: int) -> None:
        """The simulated true region of attraction (grid states whose trajectories converge),
        shaded behind the cells."""
        a, b = np.linspace(lo[0], hi[0], grid), np.linspace(lo[1], hi[1], grid)
        aa, bb = np.meshgrid(a, b)
        z0 = torch.as_tensor(np.column_stack([aa.ravel(), bb.ravel()]))
        steps = 1500
        tr = self.plant.simulate(self.controller, z0, steps,
                                 dt=None if self.plant.time == "discrete" else 0.02).numpy()
        eq = np.array([self.plant.equilibrium[v] for v in self.plant.states])
        inside = np.all((tr >= lo) & (tr <= hi), axis=(1, 2))
        conv = inside & (np.abs(np.nan_to_num(tr[:, -1], nan=1e9) - eq).max(axis=1) < 1e-2)
        ax.contourf(aa, bb, conv.reshape(aa.shape).astype(float), levels=[0.5, 1.5],
                    colors=["tab:orange"], alpha=0.25, zorder=-1)
        ax.plot([], [], color="tab:orange", alpha=0.4, lw=6, label="simulated true ROA")

    def _plot_interval(self, ax: Any, tr: np.ndarray | None, lo: float, hi: float,
                       grid: int, label: str | None) -> Any:
        """1-state plants: trajectories x(k) over the step k, the certified interval shaded
        (the grid points of the box with V ≤ γ: an estimate of the set, not its proof)."""
        name = self.plant.states[0]
        if tr is not None:
            for t in tr:
                ax.plot(np.arange(len(t)), t[:, 0], color="tab:blue", lw=0.7, alpha=0.6)
        if self.gamma is not None:
            x = np.linspace(lo, hi, grid)
            inside = x[self.contains(x[:, None])]
            if len(inside):
                ax.axhspan(inside.min(), inside.max(), color="black", alpha=0.12,
                           label=label or f"{{V ≤ γ}} ≈ [{inside.min():.3g}, {inside.max():.3g}]")
                ax.legend(loc="upper right", fontsize=8)
        ax.set_ylim(lo, hi)
        ax.set_xlabel("step" if self.plant.time == "discrete" else "RK4 step")
        ax.set_ylabel(name)
        ax.set_title(f"{self.task}: {'certified' if self.certified else 'not certified'}")
        return ax

    # ------------------------------------------------------------ keeping a result
    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready record of the module docstring."""
        proof = None if self.proof is None else self.proof.to_json()  # first: may refuse
        d: dict[str, Any] = {
            "format": FORMAT, "version": VERSION, "task": self.task,
            "certified": self.certified, "reason": self.reason,
            "states": list(self.states), "gamma": self.gamma, "area": self.area,
            "volume": self.volume, "box": {k: list(v) for k, v in self.box.items()},
            "region": None if self.region is None else self.region.to_dict(),
            "V": _poly_dict(self.V),
            "V_centered": _poly_dict(self.details.get("V_centered")),
            "center": dict(self.details.get("center", {})),
            "options": _jsonable(self.details.get("options", {})),
            "plant": _plant_record(self.plant),
            "controller": _controller_record(self.controller),
            "versions": versions(),
            "validation": {k: _solution_record(v) for k, v in self.solutions.items()},
            "timings": dict(self.timings),
        }
        if proof is not None:
            d["proof"] = proof
        return d

    def save(self, path: str | Path) -> Path:
        """Write :meth:`to_dict` as JSON to ``path``; returns the path. Read it back with
        :func:`certify.load`."""
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=1, ensure_ascii=False))
        return path

    def __repr__(self) -> str:
        size = f", area={self.area:.4g}" if self.area is not None else (
            f", volume={self.volume:.4g}" if self.volume is not None else "")
        truth = self.details.get("simulated_area")
        if size and self.certified and truth:
            size += (f" of {truth:.4g} simulated "
                     f"({(self.area or self.volume or 0.0) / truth:.0%})")
        g = f", gamma={self.gamma:.4g}" if self.gamma is not None else ""
        t = self.timings.get("total", sum(self.timings.values()))
        text = (f"Certificate({self.task}, certified={self.certified}{g}{size}, "
                f"{t:.2f} s: {self.reason})")
        return text if self.diagnosis is None else f"{text}\n{self.diagnosis}"


def read(path: str | Path, plant: Any = None, controller: nn.Module | None = None
         ) -> Certificate:
    """The :class:`Certificate` saved at ``path`` (no re-validation: see
    :func:`certify.load`). With ``plant``/``controller`` given, their fingerprints must match
    the saved ones (else :class:`~certify.errors.InvalidParameterError`), and the certificate
    can then be simulated, plotted and re-validated."""
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise InvalidParameterError(f"{path} is not JSON: {e}") from e
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise InvalidParameterError(f"{path} is not a saved certificate (format "
                                    f"{d.get('format') if isinstance(d, dict) else None!r})")
    if int(d.get("version", 0)) > VERSION:
        raise InvalidParameterError(f"{path} has certificate format version {d['version']}; "
                                    f"this library reads up to {VERSION}")
    for what, given, rec in (("plant", plant, _plant_record),
                             ("controller", controller, _controller_record)):
        saved = (d.get(what) or {}).get("fingerprint")
        if given is not None and saved != rec(given)["fingerprint"]:
            raise InvalidParameterError(
                f"the {what} passed to load is not the one {path} was certified for "
                f"(fingerprint {rec(given)['fingerprint'][:12]}… ≠ {str(saved)[:12]}…)")
    region = None if d.get("region") is None else SemialgebraicSet.from_dict(d["region"])
    states, box = _by_name(d, plant, path)
    cert = Certificate(
        bool(d["certified"]), str(d["reason"]), str(d["task"]), _poly_from(d.get("V")),
        d.get("gamma"), states, region, {}, dict(d.get("timings", {})),
        plant, controller, d.get("area"), d.get("volume"), box)
    if plant is not None and tuple(cert.states) != tuple(plant.states):
        cert.model = plant.polynomial_model(box=cert.box)
    cert.details.update(V_centered=_poly_from(d.get("V_centered")),
                        center=dict(d.get("center", {})), options=d.get("options", {}),
                        saved=d)
    return cert


def _by_name(d: dict[str, Any], plant: Any, path: Path) -> tuple[
        tuple[str, ...], dict[str, tuple[float, float]]]:
    """The saved states and box matched by name, never by key order: in the plant's order
    of states when the plant is given (the order :meth:`Certificate.contains` reads columns
    in), else in the saved ``"states"`` order; a file whose names disagree is refused."""
    states = tuple(str(s) for s in d.get("states", ()))
    raw = d.get("box", {})
    box = {str(k): (float(v[0]), float(v[1])) for k, v in raw.items()}
    users = tuple(plant.states) if plant is not None else tuple(s for s in states if s in box)
    if set(box) != set(users) or len(box) != len(raw):
        raise InvalidParameterError(
            f"{path}: the saved \"box\" names {sorted(box)}, but the states are "
            f"{sorted(users)}; the file was edited or is for another plant")
    return (users if set(states) == set(users) else states), {s: box[s] for s in users}


def versions() -> dict[str, str]:
    """The versions of this library, Python and the packages a certificate depends on."""
    out = {"python": platform.python_version()}
    for pkg in ("torch-ratnn", "torch", "numpy", "scipy", "sympy", "clarabel", "qics"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            continue
    return out


def _poly_dict(p: Polynomial | None) -> dict[str, Any] | None:
    if p is None:
        return None
    return {"vars": list(p.vars), "exponents": p.exponents.tolist(),
            "coefficients": [str(Fraction(float(c))) for c in p.coeffs]}


def _poly_from(d: dict[str, Any] | None) -> Polynomial | None:
    if d is None:
        return None
    coeffs = [Fraction(c) for c in d["coefficients"]]
    if not all(is_float(c) for c in coeffs):  # (past the float range too)
        raise InvalidParameterError("a saved coefficient of V is not a float64 number; the "
                                    "file was not written by Certificate.save")
    exps = np.array(d["exponents"], dtype=np.int64).reshape(len(coeffs), len(d["vars"]))
    return Polynomial.from_terms(tuple(d["vars"]), exps, [float(c) for c in coeffs])


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def _plant_record(plant: Any) -> dict[str, Any] | None:
    if plant is None:
        return None
    desc = {"name": plant.name, "time": plant.time, "states": list(plant.states),
            "inputs": list(plant.inputs), "dynamics": [str(e) for e in plant.dynamics],
            "dt": None if plant.dt is None else str(plant.dt),
            "equilibrium": dict(plant.equilibrium),
            "input_saturation": None if plant.input_saturation is None
            else [list(s) for s in plant.input_saturation],
            "parameters": {k: list(v) for k, v in plant.parameters.items()}}
    return {**desc, "fingerprint": _digest(json.dumps(desc, sort_keys=True, default=str))}


def _controller_record(model: nn.Module | None) -> dict[str, Any] | None:
    if model is None:
        return None
    h = hashlib.sha256(repr(model).encode())
    for name, t in model.state_dict().items():
        h.update(name.encode())
        h.update(t.detach().to(torch.float64).cpu().numpy().tobytes())
    return {"modules": repr(model), "fingerprint": h.hexdigest()}


def _solution_record(sol: Any) -> dict[str, Any]:
    v = getattr(sol, "validation", None)
    return {"solver": sol.solver, "status": sol.status, "validated": bool(sol.validated),
            "validated_bound": sol.validated_bound,
            "reason": None if v is None else v.reason,
            "argument": None if v is None else v.argument,
            "constraints": [] if v is None else
            [{"label": c.label, "ok": bool(c.ok), "method": c.method,
              "margin": float(c.min_margin)} for c in v.sos]}


def _jsonable(x: Any) -> Any:
    """``x`` with tuples as lists, numpy scalars as numbers, dataclasses (the options),
    polynomials and sets as dicts, anything else as its ``repr``."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: _jsonable(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, Polynomial):
        return _poly_dict(x)
    if isinstance(x, SemialgebraicSet):
        return x.to_dict()
    if isinstance(x, np.generic):
        return x.item()
    if x is None or isinstance(x, (bool, int, float, str)):
        return x
    return repr(x)
