"""Shared by the export and bounds tests: random supported modules, the network's actual
intermediate values under the export's variable names, and a solver for the set's fibre
over an input. (No tests here.)"""

from __future__ import annotations

import numpy as np
import torch
from numpy.polynomial import polynomial as npoly
from torch import nn

from certify.bounds.interval import flatten
from certify.poly.polynomial import Polynomial
from certify.sets.semialgebraic import SemialgebraicSet
from torch_ratnn import (
    IReLU,
    PadeActivation,
    RationalActivation,
    RationalLayer,
    RefinedRationalController,
    Rsig,
    Rtanh,
)
from torch_ratnn.monomials import monomial_exponents

KINDS = (
    "linear", "identity", "batchnorm", "relu", "hardtanh", "relu6", "tanh", "sigmoid",
    "rtanh", "rsig", "irelu", "pade", "rational_activation", "rational_layer", "refined",
    "leaky_relu",
)
RELAXED = ("tanh", "sigmoid", "batchnorm", "refined")  # enclosures, not exact (docs/export.md)
# exact, with a fibre the helper `fibre` can solve (LeakyReLU's exactness through its
# positive and negative parts is checked in exact arithmetic in tests/soundness)
EXACT = tuple(k for k in KINDS if k not in RELAXED + ("leaky_relu",))


def _randomize(module: nn.Module, gen: torch.Generator, std: float) -> nn.Module:
    with torch.no_grad():
        for p in module.parameters():
            p.copy_(torch.randn(p.shape, generator=gen, dtype=torch.float64) * std)
    return module


def make_module(kind: str, n_in: int, seed: int) -> tuple[nn.Module, int]:
    """A float64 module of ``kind`` taking ``n_in`` features, and its output count."""
    gen = torch.Generator().manual_seed(seed)
    rng = np.random.default_rng(seed)
    small = int(rng.integers(1, 4))
    if kind == "linear":
        return _randomize(nn.Linear(n_in, small, bias=bool(rng.integers(2))).double(),
                          gen, 0.8), small
    if kind == "identity":
        return nn.Identity(), n_in
    if kind == "batchnorm":
        bn = _randomize(nn.BatchNorm1d(n_in, affine=bool(rng.integers(2))).double(), gen, 1.0)
        bn.running_mean.copy_(torch.randn(n_in, generator=gen, dtype=torch.float64))
        bn.running_var.copy_(torch.rand(n_in, generator=gen, dtype=torch.float64) + 0.5)
        return bn.eval(), n_in
    if kind == "leaky_relu":
        return nn.LeakyReLU(float(rng.choice([0.01, 0.25, -0.5, 2.0]))), n_in
    if kind == "hardtanh":
        a = float(rng.uniform(-1.5, 0.5))
        return nn.Hardtanh(a, a + float(rng.uniform(0.1, 2))), n_in
    simple = {"relu": nn.ReLU, "relu6": nn.ReLU6, "tanh": nn.Tanh, "sigmoid": nn.Sigmoid,
              "rtanh": Rtanh, "rsig": Rsig, "irelu": IReLU}
    if kind in simple:
        return simple[kind](), n_in
    channels = n_in if rng.integers(2) else None
    if kind == "pade":
        m = PadeActivation(num_degree=int(rng.integers(1, 5)),
                                       den_degree=int(rng.integers(1, 4)), num_channels=channels)
        return _randomize(m.double(), gen, 0.6), n_in
    if kind == "rational_activation":
        m = RationalActivation(num_degree=int(rng.integers(1, 4)), den_degree=2,
                                           num_channels=channels)
        return _randomize(m.double(), gen, 0.6), n_in
    if kind == "rational_layer":
        m = RationalLayer(n_in, small, num_degree=int(rng.integers(1, 3)),
                                      den_degree=2, denominator="sos")
        return _randomize(m.double(), gen, 0.5), small
    if kind == "refined":
        hidden = [int(rng.integers(1, 3)) for _ in range(int(rng.integers(1, 3)))]
        m = RefinedRationalController(
            n_in, small, hidden, num_degree=int(rng.integers(0, 2)), den_degree=2)
        return _randomize(m.double(), gen, 0.4), small
    raise ValueError(kind)


def make_stack(kinds: list[str], n_in: int, seed: int, nest: bool = False) -> nn.Sequential:
    """An ``nn.Sequential`` of the given kinds (the middle ones nested when ``nest``)."""
    mods, n = [], n_in
    for i, kind in enumerate(kinds):
        m, n = make_module(kind, n, seed + 7919 * i)
        mods.append(m)
    if nest and len(mods) >= 3:
        mods = [mods[0], nn.Sequential(*mods[1:-1]), mods[-1]]
    return nn.Sequential(*mods)


def sample_box(box: list[tuple[float, float]], n: int, seed: int) -> np.ndarray:
    """Random points of the box plus its corners and centre."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array(box, dtype=np.float64).T
    pts = [lo + (hi - lo) * rng.random((n, lo.size)), ((lo + hi) / 2)[None]]
    if lo.size <= 4:
        corners = np.array(np.meshgrid(*[[a, b] for a, b in box])).reshape(lo.size, -1).T
        pts.append(corners)
    return np.concatenate(pts)


def _refined_hidden(m: nn.Module, z: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Eq. (modifitedrationalNNcont) recomputed in numpy from ``m.coefficients()``."""
    blocks = m.coefficients()
    qe = np.array(monomial_exponents(z.shape[1], m.den_degree))
    qmon = np.prod(z[:, None, :] ** qe[None], axis=2)
    out: dict[str, np.ndarray] = {}
    y = z
    for k, block in enumerate(blocks):
        pe = np.array(monomial_exponents(y.shape[1], m.num_degree)).reshape(-1, y.shape[1])
        pmon = np.prod(y[:, None, :] ** pe[None], axis=2)  # (N, M)
        p = np.einsum("ijm,nm->nij", block["numerator"].detach().numpy(), pmon)
        num = (p * y[:, None, :]).sum(axis=2)
        x = num / (qmon @ block["denominator"].detach().numpy().T)
        if k == len(blocks) - 1:
            return out, x * (z**2).sum(axis=1, keepdims=True)
        y = x + 1
        for i in range(x.shape[1]):
            out[f"hidden{k + 1}.neuron{i}.x"] = x[:, i]
            out[f"hidden{k + 1}.neuron{i}.y"] = y[:, i]
    raise AssertionError("a controller has at least one block")


def trace(model: nn.Module, names: tuple[str, ...], x: np.ndarray,
          prefix: str = "layer") -> tuple[dict[str, np.ndarray], list[tuple[np.ndarray, ...]]]:
    """The network's values at the inputs ``x`` (N, n) under the export's names (a superset
    of the set's variables), and each flattened module's (input, output) arrays."""
    values = {name: x[:, i] for i, name in enumerate(names)}
    io = []
    a = torch.tensor(x, dtype=torch.float64)
    for k, (_, m) in enumerate(flatten(model)):
        with torch.no_grad():
            b = m(a)
        an, bn = a.numpy(), b.numpy()
        io.append((an, bn))
        tag = f"{prefix}{k}"
        extra: dict[str, np.ndarray] = {}
        if isinstance(m, IReLU):
            extra = {f"neuron{i}.aux": np.sqrt(an[:, i] ** 2 + 1) for i in range(an.shape[1])}
        elif isinstance(m, PadeActivation):
            q = m.denominator_coefficients().detach().numpy()
            q = np.broadcast_to(q, (an.shape[1], q.shape[-1]))
            extra = {f"neuron{i}.aux": np.abs(npoly.polyval(an[:, i], q[i]))
                     for i in range(an.shape[1])}
            extra |= {f"neuron{i}.q": npoly.polyval(an[:, i], q[i]) for i in range(an.shape[1])}
        elif isinstance(m, RationalActivation):
            q = m.denominator_coefficients().detach().numpy()
            q = np.broadcast_to(q, (an.shape[1], q.shape[-1]))
            for i in range(an.shape[1]):
                extra[f"neuron{i}.den"] = npoly.polyval(an[:, i], q[i])
                extra[f"neuron{i}.clamp"] = np.maximum(extra[f"neuron{i}.den"],
                                                       m.denominator_lower_bound)
        elif isinstance(m, nn.LeakyReLU):
            for i in range(an.shape[1]):
                extra[f"neuron{i}.aux0"] = np.maximum(an[:, i], 0)
                extra[f"neuron{i}.aux1"] = np.maximum(-an[:, i], 0)
        elif isinstance(m, nn.Hardtanh):
            for i in range(an.shape[1]):
                extra[f"neuron{i}.aux0"] = np.maximum(an[:, i] - m.min_val, 0)
                extra[f"neuron{i}.aux1"] = np.maximum(an[:, i] - m.max_val, 0)
        elif isinstance(m, RefinedRationalController):
            extra, u = _refined_hidden(m, an)
            np.testing.assert_allclose(u, bn, rtol=1e-9, atol=1e-9)
        for i in range(an.shape[1]):
            values[f"{tag}.neuron{i}.pre"] = an[:, i]
        for i in range(bn.shape[1]):
            values[f"{tag}.neuron{i}.post"] = bn[:, i]
        values.update({f"{tag}.{key}": val for key, val in extra.items()})
        a = b
    return values, io


def scaled_residuals(polys: list[Polynomial], values: dict[str, np.ndarray]) -> np.ndarray:
    """``|p(x)| / max(1, Σ_β |p_β x^β|)`` (N, len(polys)) and the signed values: the
    residual relative to the size of the terms that cancel in float64."""
    out = []
    for p in polys:
        if not p.vars:
            out.append(np.full(len(next(iter(values.values()))), p.coeffs.sum()))
            continue
        x = np.stack([values[v] for v in p.vars], axis=1)
        mono = np.prod(x[:, None, :] ** p.exponents[None], axis=2)
        val = mono @ p.coeffs
        scale = np.maximum(1.0, np.abs(mono) @ np.abs(p.coeffs))
        out.append(val / scale)
    return np.stack(out, axis=1) if out else np.zeros((1, 0))


def assert_satisfies(s: SemialgebraicSet, values: dict[str, np.ndarray], tol: float = 1e-8):
    """Every equality to ``tol``, every inequality to ``-tol`` (relative to the terms'
    size), every box exactly."""
    missing = [v for v in s.variables if v not in values]
    assert not missing, f"variables without a forward value: {missing}"
    eq = scaled_residuals(s.equalities, values)
    if eq.size:
        j = int(np.abs(eq).max(axis=0).argmax())
        assert np.abs(eq).max() <= tol, (s.equality_labels[j], np.abs(eq[:, j]).max())
    ineq = scaled_residuals(s.inequalities, values)
    if ineq.size:
        j = int(ineq.min(axis=0).argmin())
        assert ineq.min() >= -tol, (s.inequality_labels[j], ineq[:, j].min())
    boxes = s.residuals({v: values[v] for v in s.variables})["boxes"]
    bad = np.flatnonzero(boxes.max(axis=0) > 0)
    assert not bad.size, [(s.variables[i], s.boxes[s.variables[i]]) for i in bad]


def fibre(s: SemialgebraicSet, known: dict[str, float], tol: float = 1e-7) -> list[dict]:
    """All points of ``s`` that extend ``known``, found by repeatedly solving an equality
    with a single unknown for its real roots and pruning by every constraint whose
    variables are all known."""
    def violated() -> bool:
        """Some constraint fails by more than ``tol`` relative to the size of its terms."""
        for polys, sign in ((s.equalities, 0), (s.inequalities, 1)):
            for p in polys:
                if all(v in known for v in p.vars):
                    at = {v: np.array([known[v]]) for v in p.vars}
                    val = float(p.evaluate(at)[0]) if p.vars else float(p.coeffs.sum())
                    size = Polynomial.from_terms(p.vars, p.exponents, np.abs(p.coeffs))
                    err = tol * (1 + (float(size.evaluate({v: abs(a) for v, a in at.items()})[0])
                                      if p.vars else abs(val)))
                    if (abs(val) > err) if sign == 0 else (val < -err):
                        return True
        return any(not lo - tol * (1 + abs(lo)) <= known[v] <= hi + tol * (1 + abs(hi))
                   for v, (lo, hi) in s.boxes.items() if v in known)

    if violated():
        return []
    if len(known) == s.n_vars:
        return [dict(known)]
    for h in s.equalities:
        unknown = [v for v in h.vars if v not in known]
        if len(unknown) != 1:
            continue
        uni = h.subs({v: known[v] for v in h.vars if v in known})
        var = unknown[0]
        coeffs = [uni.coefficient([k]) for k in range(uni.degree + 1)] if uni.vars else []
        if not any(coeffs[1:]):
            continue
        roots = np.roots(coeffs[::-1])
        scale = 1 + np.abs(roots)
        real = roots.real[np.abs(roots.imag) <= 1e-6 * scale]
        out = []
        for r in np.unique(real):
            out += fibre(s, {**known, var: float(r)}, tol)
        return out
    raise AssertionError(f"no equality determines {[v for v in s.variables if v not in known]}")
