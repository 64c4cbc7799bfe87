"""The built-in encodings, one function per module kind (docs/export.md; paper, section
"Rational Approximations" and eqs. (newrationalnn),
(modifitedrationalNNcont)). Each takes ``(module, ctx)``, adds its variables and
constraints through the :class:`~certify.encode.context.EncodingContext` and returns its
outputs. ``v`` is a pre-activation, ``φ`` the neuron's output.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
from torch import nn

from certify.bounds.interval import (
    BUILTIN_BOUNDERS,
    as_numpy,
    batchnorm_affine,
    denominator_bounds,
    per_feature,
)
from certify.bounds.rigorous import sqrt_enclosure
from certify.encode.algebra import affine_map, compose, univariate
from certify.encode.context import EncodingContext
from certify.encode.exact import ExactPoly
from certify.encode.registry import register_encoding
from certify.encode.relaxations import SShapeRelaxation, sigmoid_relaxation, tanh_relaxation
from certify.errors import InvalidParameterError
from certify.poly.polynomial import Polynomial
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

Polys = list[Polynomial]


def encode_linear(m: nn.Linear, ctx: EncodingContext) -> Polys:
    """v = W x + b, carried as exact affine expressions (no new variables; with
    ``linear="equality"`` the consumer binds them to ``.pre`` variables). Composed with an
    affine input, the exact coefficients may not be float64 numbers: then the inputs are
    bound to ``.pre`` variables first, so each layer keeps its own weights."""
    w, b = as_numpy(m.weight), None if m.bias is None else as_numpy(m.bias)
    out = affine_map(w, b, ctx.inputs)
    if all(o.is_float() for o in out):
        return out
    return affine_map(w, b, ctx.bound_inputs())


def encode_identity(m: nn.Module, ctx: EncodingContext) -> Polys:
    """The inputs, unchanged."""
    return ctx.inputs


def encode_batchnorm(m: nn.BatchNorm1d, ctx: EncodingContext) -> Polys:
    """Eval-mode BatchNorm1d, y = γ (x − μ)/√(σ² + ε) + β. The square root is not a
    float64 number in general, so y gets variables ``neuron{i}.post`` with the two
    inequalities ``|y − (s̃ (x − μ) + β)| ≤ δ``, s̃ the float64 scale and δ a rigorous bound
    of ``|s − s̃| · |x − μ|`` on the box (paper: the set contains the forward passes)."""
    s_float, _ = batchnorm_affine(m)
    xs = ctx.pre()
    ys = ctx.neuron_variables("post", ctx.bounds.post)
    mean, var = as_numpy(m.running_mean), as_numpy(m.running_var)
    gamma = np.ones_like(mean) if m.weight is None else as_numpy(m.weight)
    beta = np.zeros_like(mean) if m.bias is None else as_numpy(m.bias)
    lo, hi = ctx.bounds.pre
    for i, (x, y) in enumerate(zip(xs, ys, strict=True)):
        root = sqrt_enclosure(Fraction(float(var[i])) + Fraction(float(m.eps)))
        g = Fraction(float(gamma[i]))
        scales = (g / root[0], g / root[1])
        s = Fraction(float(s_float[i]))
        miss = max(abs(scales[0] - s), abs(scales[1] - s))
        if miss and not (np.isfinite(lo[i]) and np.isfinite(hi[i])):
            raise InvalidParameterError(
                f"{ctx.name}.neuron{i}: batchnorm: the pre-activation interval [{lo[i]:.3g}, "
                f"{hi[i]:.3g}] is unbounded (past the float64 range), so the rounding of the "
                "scale 1/√(σ² + ε) cannot be bounded; rescale the network")
        dev = max(abs(Fraction(float(lo[i])) - Fraction(float(mean[i]))),
                  abs(Fraction(float(hi[i])) - Fraction(float(mean[i])))) if miss else 0
        delta = miss * dev
        affine = s * (x - float(mean[i])) + float(beta[i])
        ctx.inequality(y - affine + delta, f"neuron{i}: batchnorm, lower")
        ctx.inequality(affine + delta - y, f"neuron{i}: batchnorm, upper")
    return ys


def _phase(ctx: EncodingContext, i: int, shift: float = 0.0) -> int:
    """+1 when the rigorous bounds put pre-activation i − ``shift`` ≥ 0 on the whole box,
    −1 when ≤ 0, else 0: a neuron of fixed phase is exactly affine there
    (docs/certify.md, "Networks with biases")."""
    lo, hi = ctx.bounds.pre
    if float(lo[i]) - shift >= 0:
        return 1
    return -1 if float(hi[i]) - shift <= 0 else 0


def _relu(ctx: EncodingContext, v: Polynomial, phi: Polynomial, label: str,
          phase: int = 0) -> None:
    """φ = max(v, 0) exactly: φ ≥ 0, φ − v ≥ 0, φ(φ − v) = 0; for a fixed ``phase`` the one
    equality φ − v = 0 (active) or φ = 0 (inactive)."""
    if phase:
        ctx.equality(phi - v if phase > 0 else phi,
                     f"{label}: ReLU {'active' if phase > 0 else 'inactive'} on the box")
        return
    ctx.inequality(phi, f"{label}: ReLU φ ≥ 0")
    ctx.inequality(phi - v, f"{label}: ReLU φ − v ≥ 0")
    ctx.equality(phi * (phi - v), f"{label}: ReLU φ(φ − v) = 0")


def encode_relu(m: nn.Module, ctx: EncodingContext) -> Polys:
    """ReLU: φ ≥ 0, φ − v ≥ 0, φ(φ − v) = 0."""
    vs = ctx.pre()
    phis = ctx.neuron_variables("post", ctx.bounds.post)
    for i, (v, phi) in enumerate(zip(vs, phis, strict=True)):
        _relu(ctx, v, phi, f"neuron{i}", _phase(ctx, i))
    return phis


def encode_leaky_relu(m: nn.LeakyReLU, ctx: EncodingContext) -> Polys:
    """LeakyReLU, φ = v for v ≥ 0 and α v below. For 0 ≤ α ≤ 1, φ = max(v, α v):
    φ − v ≥ 0, φ − α v ≥ 0, (φ − v)(φ − α v) = 0, where the coefficients (1 + α) of the
    complementarity are float64 numbers; otherwise exactly through the positive and
    negative parts r = ``aux0``, s = ``aux1``: v − r + s = 0, r ≥ 0, s ≥ 0, r s = 0,
    φ − r + α s = 0."""
    alpha = float(m.negative_slope)
    vs = ctx.pre()
    direct = 0 <= alpha <= 1 and ExactPoly.of(1 + Fraction(alpha)).is_float()
    if not direct:
        r = ctx.neuron_variables("aux0", ctx.bounds.internal["aux0"])
        n = ctx.neuron_variables("aux1", ctx.bounds.internal["aux1"])
    phis = ctx.neuron_variables("post", ctx.bounds.post)
    for i, (v, phi) in enumerate(zip(vs, phis, strict=True)):
        phase = _phase(ctx, i)
        if phase:
            ctx.equality(phi - v if phase > 0 else phi - alpha * v,
                         f"neuron{i}: LeakyReLU {'active' if phase > 0 else 'inactive'} "
                         "on the box")
            continue
        if direct:
            ctx.inequality(phi - v, f"neuron{i}: LeakyReLU φ − v ≥ 0")
            ctx.inequality(phi - alpha * v, f"neuron{i}: LeakyReLU φ − αv ≥ 0")
            ctx.equality((phi - v) * (phi - alpha * v), f"neuron{i}: LeakyReLU (φ − v)(φ − αv) = 0")
            continue
        ctx.equality(v - r[i] + n[i], f"neuron{i}: LeakyReLU v − r + s = 0")
        ctx.inequality(r[i], f"neuron{i}: LeakyReLU r ≥ 0")
        ctx.inequality(n[i], f"neuron{i}: LeakyReLU s ≥ 0")
        ctx.equality(r[i] * n[i], f"neuron{i}: LeakyReLU r s = 0")
        ctx.equality(phi - r[i] + alpha * n[i], f"neuron{i}: LeakyReLU φ − r + αs = 0")
    return phis


def encode_hardtanh(m: nn.Hardtanh, ctx: EncodingContext) -> Polys:
    """Saturation through two ReLUs: sat(v) = a + relu(v − a) − relu(v − b) on [a, b], with
    ``aux0`` = relu(v − a), ``aux1`` = relu(v − b)."""
    a, b = float(m.min_val), float(m.max_val)
    vs = ctx.pre()
    internal = ctx.bounds.internal
    r0 = ctx.neuron_variables("aux0", internal["aux0"])
    r1 = ctx.neuron_variables("aux1", internal["aux1"])
    phis = ctx.neuron_variables("post", ctx.bounds.post)
    for i, v in enumerate(vs):
        _relu(ctx, v - a, r0[i], f"neuron{i}.aux0", _phase(ctx, i, a))
        _relu(ctx, v - b, r1[i], f"neuron{i}.aux1", _phase(ctx, i, b))
        ctx.equality(phis[i] - a - r0[i] + r1[i], f"neuron{i}: saturation φ = a + aux0 − aux1")
    return phis


def encode_rtanh(m: nn.Module, ctx: EncodingContext) -> Polys:
    """Rtanh, eq. (rtanheq): (v² + 4)φ − 4v = 0."""
    vs = ctx.pre()
    phis = ctx.neuron_variables("post", ctx.bounds.post)
    for i, (v, phi) in enumerate(zip(vs, phis, strict=True)):
        ctx.equality((v * v + 4) * phi - 4 * v, f"neuron{i}: Rtanh")
    return phis


def encode_rsig(m: nn.Module, ctx: EncodingContext) -> Polys:
    """Rsig: 2(v² + 16)φ − (v + 4)² = 0."""
    vs = ctx.pre()
    phis = ctx.neuron_variables("post", ctx.bounds.post)
    for i, (v, phi) in enumerate(zip(vs, phis, strict=True)):
        ctx.equality(2 * (v * v + 16) * phi - (v + 4) ** 2, f"neuron{i}: Rsig")
    return phis


def encode_irelu(m: nn.Module, ctx: EncodingContext) -> Polys:
    """IReLU with y = √(v² + 1) (``aux``): φ − y − v + 1 = 0, y² − v² − 1 = 0, y ≥ 0."""
    vs = ctx.pre()
    ys = ctx.neuron_variables("aux", ctx.bounds.internal["aux"])
    phis = ctx.neuron_variables("post", ctx.bounds.post)
    for i, (v, y, phi) in enumerate(zip(vs, ys, phis, strict=True)):
        ctx.equality(phi - y - v + 1, f"neuron{i}: IReLU φ − y − v + 1 = 0")
        ctx.equality(y * y - v * v - 1, f"neuron{i}: IReLU y² − v² − 1 = 0")
        ctx.inequality(y, f"neuron{i}: IReLU y ≥ 0")
    return phis


def encode_pade(m: nn.Module, ctx: EncodingContext) -> Polys:
    """Padé unit φ = P(v)/(1 + |Q(v)|) with a = |Q(v)| (``aux``): φ(1 + a) − P(v) = 0,
    a² − Q(v)² = 0, a ≥ 0. Where the coefficients of Q² are not float64 numbers, the
    variable ``neuron{i}.q`` = Q(v) keeps it exact: q − Q(v) = 0, a² − q² = 0."""
    v_all = ctx.pre()
    p = per_feature(m.numerator_coefficients(), len(v_all))
    q = per_feature(m.denominator_coefficients(), len(v_all))
    auxes = ctx.neuron_variables("aux", ctx.bounds.internal["aux"])
    phis = ctx.neuron_variables("post", ctx.bounds.post)
    for i, (v, a, phi) in enumerate(zip(v_all, auxes, phis, strict=True)):
        qv = univariate(q[i], v)
        ctx.equality(phi * (1 + a) - univariate(p[i], v), f"neuron{i}: Padé φ(1 + a) − P(v) = 0")
        square = a * a - qv * qv
        if not square.is_float():
            top = float(ctx.bounds.internal["aux"][1][i])
            qvar = ctx.variable(f"neuron{i}.q", (-top, top))
            ctx.equality(qvar - qv, f"neuron{i}: Padé q − Q(v) = 0")
            square = ExactPoly.of(a * a - qvar * qvar)
            ctx.equality(square, f"neuron{i}: Padé a² − q² = 0")
        else:
            ctx.equality(square, f"neuron{i}: Padé a² − Q(v)² = 0")
        ctx.inequality(a, f"neuron{i}: Padé a ≥ 0")
    return phis


def encode_rational_activation(m: nn.Module, ctx: EncodingContext) -> Polys:
    """φ = P(v)/max(Q(v), ε), as the kernel evaluates it. Where the rigorous lower bound of
    Q on the pre-activation interval is ≥ ε: φ Q(v) − P(v) = 0 and Q(v) − ε ≥ 0 (implied,
    but it helps certificates). Elsewhere the clamp may be active (the float64 expanded
    coefficients of ε + ‖Lᵀ m(v)‖² can dip below ε) and is encoded exactly with
    ``neuron{i}.den`` = Q(v) and ``neuron{i}.clamp`` = d = max(Q(v), ε): den − Q(v) = 0,
    d − ε ≥ 0, d − den ≥ 0, (d − ε)(d − den) = 0, φ d − P(v) = 0."""
    v_all = ctx.pre()
    p = per_feature(m.numerator_coefficients(), len(v_all))
    q = per_feature(m.denominator_coefficients(), len(v_all))
    eps = float(m.denominator_lower_bound)
    den_lo, den_hi = ctx.bounds.internal["den"]
    phis = ctx.neuron_variables("post", ctx.bounds.post)
    for i, (v, phi) in enumerate(zip(v_all, phis, strict=True)):
        qv = univariate(q[i], v)
        if den_lo[i] >= eps:
            ctx.equality(phi * qv - univariate(p[i], v),
                         f"neuron{i}: rational φ Q(v) − P(v) = 0")
            ctx.inequality(qv - eps, f"neuron{i}: rational Q(v) − ε ≥ 0")
            continue
        den = ctx.variable(f"neuron{i}.den", (float(den_lo[i]), float(den_hi[i])))
        d = ctx.variable(f"neuron{i}.clamp", (eps, max(eps, float(den_hi[i]))))
        ctx.equality(den - qv, f"neuron{i}: rational den − Q(v) = 0")
        ctx.inequality(d - eps, f"neuron{i}: clamp d − ε ≥ 0")
        ctx.inequality(d - den, f"neuron{i}: clamp d − den ≥ 0")
        ctx.equality(ExactPoly.of(d - eps) * (d - den), f"neuron{i}: clamp (d − ε)(d − den) = 0")
        ctx.equality(phi * d - univariate(p[i], v), f"neuron{i}: rational φ d − P(v) = 0")
    return phis


def _denominator_inequality(ctx: EncodingContext, q: Polynomial, qlo: float, qhi: float,
                            label: str) -> None:
    """q − δ ≥ 0 (or −q − δ ≥ 0 for a negative denominator), δ > 0 the interval bound of
    |q| on the box."""
    if qlo > 0:
        ctx.inequality(q - qlo, f"{label}: denominator q − δ ≥ 0")
    else:
        ctx.inequality(qhi - q, f"{label}: denominator −q − δ ≥ 0")


def encode_rational_layer(m: nn.Module, ctx: EncodingContext) -> Polys:
    """Eq. (newrationalnn), x_i = p_i(x)/q_i(x): x_i q_i(x) − p_i(x) = 0 and q_i(x) ≥ δ_i,
    δ_i = max(ε, interval lower bound) > 0 (for ``denominator="free"`` the interval bound
    must exclude 0, else :class:`InvalidParameterError`)."""
    x = ctx.pre()
    pc, qc = as_numpy(m.numerator_coefficients()), as_numpy(m.denominator_coefficients())
    pe, qe = monomial_exponents(len(x), m.num_degree), monomial_exponents(len(x), m.den_degree)
    qlo, qhi = denominator_bounds(qc, qe, *ctx.bounds.pre, m.denominator_lower_bound)
    outs = ctx.neuron_variables("post", ctx.bounds.post)
    for i, out in enumerate(outs):
        q = compose(qe, qc[i], x)
        ctx.equality(out * q - compose(pe, pc[i], x), f"neuron{i}: rational x q(x) − p(x) = 0")
        _denominator_inequality(ctx, q, float(qlo[i]), float(qhi[i]), f"neuron{i}")
    return outs


def encode_refined_controller(m: nn.Module, ctx: EncodingContext) -> Polys:
    """Eq. (modifitedrationalNNcont) with variables x^{k+1} (``hidden{k+1}.neuron{i}.x``),
    y^{k+1} (``….y``) and u (``neuron{i}.post``):
    q_i^k(z) x_i^{k+1} − Σ_j p_ij^k(y^k) y_j^k = 0, y^{k+1} − x^{k+1} − 1 = 0,
    q_i^ℓ(z) u_i − (Σ_j p_ij^ℓ(y^ℓ) y_j^ℓ) Σ_m z_m² = 0, and q_i^k(z) ≥ δ > 0."""
    z = ctx.pre()
    blocks = m.coefficients()
    q_exp = monomial_exponents(len(z), m.den_degree)
    z_norm2 = sum((zi * zi for zi in z), Polynomial.zero())
    y = z
    for k, block in enumerate(blocks):
        last = k == len(blocks) - 1
        p_exp = monomial_exponents(len(y), m.num_degree)
        pc, qc = as_numpy(block["numerator"]), as_numpy(block["denominator"])
        qlo, qhi = denominator_bounds(qc, q_exp, *ctx.bounds.pre, m.denominator_lower_bound)
        group = "" if last else f"hidden{k + 1}."
        if last:
            xs = ctx.neuron_variables("post", ctx.bounds.post)
        else:
            xs = ctx.neuron_variables("x", ctx.bounds.internal[f"hidden{k + 1}.x"], group)
        for i, x in enumerate(xs):
            num = sum((compose(p_exp, pc[i, j], y) * y[j] for j in range(len(y))),
                      Polynomial.zero())
            q = compose(q_exp, qc[i], z)
            label = f"{group}neuron{i}"
            ctx.equality(q * x - (num * z_norm2 if last else num), f"{label}: rational q x − Σ p y")
            _denominator_inequality(ctx, q, float(qlo[i]), float(qhi[i]), label)
        if not last:
            ys = ctx.neuron_variables("y", ctx.bounds.internal[f"hidden{k + 1}.y"], group)
            for i, (x, yi) in enumerate(zip(xs, ys, strict=True)):
                ctx.equality(yi - x - 1, f"{group}neuron{i}: y − x − 1 = 0")
            y = ys
    return xs


def _sshape(ctx: EncodingContext, r: SShapeRelaxation, kind: str) -> Polys:
    """Band and sector inequalities of :mod:`certify.encode.relaxations`."""
    vs = ctx.pre()
    phis = ctx.neuron_variables("post", ctx.bounds.post)
    for i, (v, phi) in enumerate(zip(vs, phis, strict=True)):
        s, c = float(r.slope[i]), r.offset
        ctx.inequality(phi - s * v - float(r.lower[i]), f"neuron{i}: {kind} band, lower")
        ctx.inequality(s * v + float(r.upper[i]) - phi, f"neuron{i}: {kind} band, upper")
        a, b = float(r.sector_lo[i]), float(r.sector_hi[i])
        ctx.inequality((phi - c - a * v) * (b * v - phi + c), f"neuron{i}: {kind} sector")
    return phis


def encode_tanh(m: nn.Module, ctx: EncodingContext) -> Polys:
    """tanh (not semi-algebraic): the sound band and sector of
    :func:`~certify.encode.relaxations.tanh_relaxation` on each pre-activation interval."""
    return _sshape(ctx, tanh_relaxation(*ctx.bounds.pre), "tanh")


def encode_sigmoid(m: nn.Module, ctx: EncodingContext) -> Polys:
    """Sigmoid (not semi-algebraic): :func:`~certify.encode.relaxations.sigmoid_relaxation`."""
    return _sshape(ctx, sigmoid_relaxation(*ctx.bounds.pre), "sigmoid")


for _type, _encoder in {
    nn.Linear: encode_linear,
    nn.Identity: encode_identity,
    nn.Dropout: encode_identity,
    nn.Flatten: encode_identity,
    nn.LeakyReLU: encode_leaky_relu,
    nn.BatchNorm1d: encode_batchnorm,
    nn.ReLU: encode_relu,
    nn.Hardtanh: encode_hardtanh,
    nn.ReLU6: encode_hardtanh,
    nn.Tanh: encode_tanh,
    nn.Sigmoid: encode_sigmoid,
    Rtanh: encode_rtanh,
    Rsig: encode_rsig,
    IReLU: encode_irelu,
    PadeActivation: encode_pade,
    RationalActivation: encode_rational_activation,
    RationalLayer: encode_rational_layer,
    RefinedRationalController: encode_refined_controller,
}.items():
    register_encoding(_type, _encoder, bounder=BUILTIN_BOUNDERS[_type])
