"""Fused ``torch.autograd.Function`` kernels behind :mod:`torch_ratnn.functional`.

Every kernel saves only its inputs and recomputes what the backward needs. The backward
has two forms. The fast one, for an ordinary ``.backward()``, writes its temporaries in
place (and, for the polynomial ratios, evaluates P, P', Q, Q' and all coefficient
gradients as matrix products with one table of powers of x), so that one eager forward
+ backward touches memory as few times as possible. The plain one is out of place and
differentiable; it runs when the backward itself is differentiated (double backward,
``torch.func`` transforms, recognised by grad mode being on) and under ``torch.compile``,
whose Inductor fuses it. Forward mode (``jvp``: ``torch.func.jvp``, ``jacfwd``,
``hessian``, ``torch.autograd.forward_ad``) is analytic too, out of place. Each kernel
also has a plain forward formula of ordinary tensor operations, which export, tracing
and ``vmap`` over coefficients run.

dtype policy (:mod:`torch_ratnn._dtype`): float16/bfloat16 are computed in float32; the
gradients have the dtypes of the tensors they belong to.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import Tensor

from torch_ratnn._dtype import compute, result_dtype


def _const(value: float, like: Tensor) -> Tensor:
    return like.new_full((), value)


# --------------------------------------------------------------------------- pointwise
# Rtanh(x) = 4x / (x² + 4) = x / (1 + x²/4); Rtanh'(x) = 2r² - r with r = 1 / (1 + x²/4).


def _rtanh(x: Tensor) -> Tensor:
    d = torch.addcmul(_const(1.0, x), x, x, value=0.25)
    return torch.div(x, d, out=d)


def _rtanh_grad(x: Tensor) -> Tensor:
    d = torch.addcmul(_const(-1.0, x), x, x, value=-0.25)  # -1/r
    d.reciprocal_()  # -r
    return d.addcmul_(d, d, value=2.0)  # 2r² - r


def rtanh_plain(x: Tensor) -> Tensor:
    return x / (1.0 + 0.25 * x * x)


def _rtanh_grad_plain(x: Tensor) -> Tensor:
    r = 1.0 / (1.0 + 0.25 * x * x)
    return r * (2.0 * r - 1.0)


# Rsig(x) = (x + 4)² / (2(x² + 16)) = 1/2 + x / e with e = 4 + x²/4; Rsig'(x) = 8s² + s, s = -1/e.


def _rsig(x: Tensor) -> Tensor:
    e = torch.addcmul(_const(4.0, x), x, x, value=0.25)
    return torch.addcdiv(_const(0.5, x), x, e, out=e)


def _rsig_grad(x: Tensor) -> Tensor:
    s = torch.addcmul(_const(-4.0, x), x, x, value=-0.25)  # -e
    s.reciprocal_()
    return s.addcmul_(s, s, value=8.0)


def rsig_plain(x: Tensor) -> Tensor:
    return 0.5 + x / (4.0 + 0.25 * x * x)


def _rsig_grad_plain(x: Tensor) -> Tensor:
    s = -1.0 / (4.0 + 0.25 * x * x)
    return s * (8.0 * s + 1.0)


# IReLU(x) = sqrt(x² + 1) + x - 1 = x + x² / (1 + sqrt(x² + 1)) (no cancellation near 0);
# IReLU'(x) = 1 + x / sqrt(x² + 1).


def _irelu(x: Tensor) -> Tensor:
    d = torch.addcmul(_const(1.0, x), x, x)
    d.sqrt_().add_(1.0)
    torch.div(x, d, out=d)
    return torch.addcmul(x, x, d, out=d)


def _irelu_grad(x: Tensor) -> Tensor:
    d = torch.addcmul(_const(1.0, x), x, x)
    return d.rsqrt_().mul_(x).add_(1.0)


def irelu_plain(x: Tensor) -> Tensor:
    return x + x * x / (1.0 + torch.sqrt(x * x + 1.0))


def _irelu_grad_plain(x: Tensor) -> Tensor:
    return 1.0 + x * torch.rsqrt(x * x + 1.0)


def _pointwise(
    name: str,
    value: Callable[[Tensor], Tensor],
    grad: Callable[[Tensor], Tensor],
    grad_plain: Callable[[Tensor], Tensor],
    forward_mode: bool = True,
) -> type[torch.autograd.Function]:
    """An autograd Function ``y = value(x)`` whose backward is ``grad(x) * dy`` and whose
    forward-mode derivative (``jvp``: ``torch.func.jvp``, ``jacfwd``, ``hessian``,
    ``torch.autograd.forward_ad``) is ``grad(x) * dx``. ``forward_mode=False`` leaves the
    ``jvp`` out: the variant ``torch.compile`` traces (Dynamo refuses a custom ``jvp``)."""

    def forward(x: Tensor) -> Tensor:
        return value(compute(x)).to(result_dtype(x))

    def setup_context(ctx, inputs, output) -> None:
        ctx.save_for_backward(inputs[0])
        ctx.save_for_forward(inputs[0])

    def backward(ctx, grad_out: Tensor) -> Tensor:
        (x,) = ctx.saved_tensors
        xc = compute(x)
        if torch.is_grad_enabled():  # double backward or torch.func: differentiable ops
            return (grad_plain(xc) * grad_out).to(x.dtype)
        return grad(xc).mul_(grad_out).to(x.dtype)

    def jvp(ctx, x_tangent: Tensor) -> Tensor:
        (x,) = ctx.saved_tensors
        return (grad_plain(compute(x)) * x_tangent).to(result_dtype(x))

    def vmap(info, in_dims, x):
        return function.apply(x), in_dims[0]

    members = {
        "forward": staticmethod(forward),
        "setup_context": staticmethod(setup_context),
        "backward": staticmethod(backward),
        "vmap": staticmethod(vmap),
        "__doc__": f"Fused {name} with an analytic backward that saves only the input.",
    }
    if forward_mode:
        members["jvp"] = staticmethod(jvp)
    suffix = "Function" if forward_mode else "CompiledFunction"
    function = type(f"{name}{suffix}", (torch.autograd.Function,), members)
    return function


RtanhFunction = _pointwise("Rtanh", _rtanh, _rtanh_grad, _rtanh_grad_plain)
RsigFunction = _pointwise("Rsig", _rsig, _rsig_grad, _rsig_grad_plain)
IReLUFunction = _pointwise("IReLU", _irelu, _irelu_grad, _irelu_grad_plain)
RtanhCompiledFunction = _pointwise("Rtanh", _rtanh, _rtanh_grad, _rtanh_grad_plain, False)
RsigCompiledFunction = _pointwise("Rsig", _rsig, _rsig_grad, _rsig_grad_plain, False)
IReLUCompiledFunction = _pointwise("IReLU", _irelu, _irelu_grad, _irelu_grad_plain, False)


# ---------------------------------------------------------------- polynomial ratios
# y = P(x) / D(Q(x)) with D(Q) = 1 + |Q| (Padé unit), max(Q, floor) or Q (raw rational).
# Coefficients are ascending, shape (K,) shared or (C, K) per channel (the last dim of x).


def _horner(x: Tensor, coeffs: Sequence[Tensor]) -> Tensor:
    """Σ_k c_k x^k by Horner's rule, into one fresh tensor of the shape of ``x``."""
    if len(coeffs) == 1:
        return torch.zeros_like(x).add_(coeffs[0])
    p = (x * coeffs[-1]).add_(coeffs[-2])
    for c in reversed(coeffs[:-2]):
        torch.addcmul(c, p, x, out=p)
    return p


def ratio_plain(
    x: Tensor, numerator: Tensor, denominator: Tensor, absolute: bool, floor: float | None
) -> Tensor:
    """P(x) / D(Q(x)) with ordinary differentiable tensor operations."""

    def poly(c: Tensor) -> Tensor:
        coeffs = c.unbind(-1)
        out = coeffs[-1]
        for ck in reversed(coeffs[:-1]):
            out = out * x + ck
        return out

    q = poly(denominator)
    den = 1.0 + q.abs() if absolute else (q if floor is None else q.clamp_min(floor))
    return poly(numerator) / den


def _denominator_slope(q: Tensor, absolute: bool, floor: float | None) -> Tensor | None:
    """dD/dQ: sign(Q) with +1 at Q = 0 for the Padé unit, the floor's mask, or None (= 1)."""
    if absolute:
        return torch.copysign(torch.ones_like(q), q)
    if floor is not None:
        return (q >= floor).to(q.dtype)
    return None


def _backward_plain(x, g, a, b, absolute, floor, needs):
    """Differentiable backward (double backward, torch.func): Horner, out of place."""

    def moments(w: Tensor, c: Tensor) -> Tensor:
        out, t = [], w
        for k in range(c.shape[-1]):
            t = w if k == 0 else t * x
            out.append(t.reshape(-1, x.shape[-1]).sum(0) if c.dim() == 2 else t.sum())
        return torch.stack(out, dim=-1)

    p, dp = _value_and_slope(x, a)
    q, dq = _value_and_slope(x, b)
    slope = _denominator_slope(q, absolute, floor)
    den = 1.0 + q.abs() if absolute else (q if floor is None else q.clamp_min(floor))
    g_num = g / den  # dL/dP
    g_den = g_num * p / den  # -dL/dD
    if slope is not None:
        g_den = g_den * slope
    grad_x = g_num * dp - g_den * dq if needs[0] else None
    grad_a = moments(g_num, a) if needs[1] else None
    grad_b = -moments(g_den, b) if needs[2] else None
    return grad_x, grad_a, grad_b


def _tangent_plain(x, a, b, absolute, floor, x_t, a_t, b_t):
    """The forward-mode derivative of ``P(x) / D(Q(x))`` along ``(x_t, a_t, b_t)`` (any may
    be None), with differentiable tensor operations (so ``hessian`` works through it)."""
    p, dp = _value_and_slope(x, a)
    q, dq = _value_and_slope(x, b)
    slope = _denominator_slope(q, absolute, floor)
    den = 1.0 + q.abs() if absolute else (q if floor is None else q.clamp_min(floor))
    tp, tq = torch.zeros_like(p), torch.zeros_like(q)
    if x_t is not None:
        tp, tq = tp + dp * x_t, tq + dq * x_t
    if a_t is not None:
        tp = tp + _value_and_slope(x, a_t)[0]
    if b_t is not None:
        tq = tq + _value_and_slope(x, b_t)[0]
    if slope is not None:
        tq = tq * slope
    return (tp - p * tq / den) / den


def _value_and_slope(x: Tensor, c: Tensor) -> tuple[Tensor, Tensor]:
    """``Σ c_k x^k`` and its derivative in x, by Horner's rule (out of place)."""
    coeffs = c.unbind(-1)
    value, slope = coeffs[-1], torch.zeros_like(coeffs[-1])
    for ck in reversed(coeffs[:-1]):
        slope = slope * x + value
        value = value * x + ck
    return value, slope


def _backward_fast(x, g, a, b, absolute, floor, needs):
    """In-place backward: one table of powers V[k] = x^k, then P, P', Q, Q' and every
    coefficient gradient by (batched) matrix products with V; channels are the batch.
    """
    m1, n1 = a.shape[-1], b.shape[-1]
    if a.dim() == 2 or b.dim() == 2:
        channels = x.shape[-1]
        xs = x.reshape(-1, channels).T.contiguous()  # (C, N)
        gs = g.reshape(-1, channels).T.contiguous()
    else:
        channels = 1
        xs, gs = x.reshape(1, -1), g.reshape(1, -1)
    size = xs.shape[1]
    k = max(m1, n1)
    powers = xs.new_empty(channels, k, size)
    powers[:, 0].fill_(1.0)
    if k > 1:
        powers[:, 1].copy_(xs)
    for i in range(2, k):
        torch.mul(powers[:, i - 1], xs, out=powers[:, i])
    # rows of the coefficient matrix: P', Q', Q, P in the power basis
    mat = xs.new_zeros(channels, 4, k)
    for value, slope, c in ((3, 0, a), (2, 1, b)):
        c = c.expand(channels, c.shape[-1])
        mat[:, value, : c.shape[-1]] = c
        mat[:, slope, : c.shape[-1] - 1] = c[:, 1:] * torch.arange(
            1, c.shape[-1], dtype=c.dtype, device=c.device
        )
    rows = torch.bmm(mat, powers)  # (C, 4, N)
    dp, dq, q, p = rows.unbind(1)
    slope = powers[:, 0]  # the row of ones becomes dD/dQ
    if absolute:
        slope.copysign_(q)
        den = q.abs_().add_(1.0)
    elif floor is not None:
        slope.mul_(q >= floor)
        den = q.clamp_min_(floor)
    else:
        den = q
    p.div_(den)  # y
    if absolute or floor is not None:
        p.mul_(slope)  # y · dD/dQ
    g_num = torch.div(gs, den, out=den)  # dL/dP, in the row of Q
    g_den = p.mul_(g_num)  # -dL/dQ, in the row of P
    weights = rows[:, 2:]  # (C, 2, N): g_num, g_den
    grad_x = grad_a = grad_b = None
    if needs[1] or needs[2]:
        # [Σ_n w·x^k] for k < K and both weights: one pass over the power table
        higher = torch.bmm(powers[:, 1:], weights.transpose(1, 2))  # (C, K-1, 2)
        moments = torch.cat([weights.sum(-1).unsqueeze(1), higher], dim=1)  # (C, K, 2)
        grad_a = _reduce(moments[:, :m1, 0], a.dim())
        grad_b = _reduce(moments[:, :n1, 1], b.dim()).neg()
    if needs[0]:
        grad_x = torch.mul(dp, g_num).sub_(dq.mul_(g_den))
        grad_x = grad_x.T.reshape(x.shape) if channels > 1 else grad_x.reshape(x.shape)
    return grad_x, grad_a, grad_b


def _reduce(per_channel: Tensor, dim: int) -> Tensor:
    """Coefficient gradients (C, K) summed over channels when the coefficients are shared."""
    return per_channel if dim == 2 else per_channel.sum(0)


class RatioFunction(torch.autograd.Function):
    """Fused ``P(x) / D(Q(x))``: Horner forward, analytic backward for x and coefficients.

    ``apply(x, numerator, denominator, absolute, floor)``. The Padé unit takes
    ``d|Q|/dQ = 1`` at ``Q = 0`` (not torch's 0), so that a zero denominator polynomial,
    e.g. the identity initialisation, stays trainable.
    """

    @staticmethod
    def forward(x, numerator, denominator, absolute, floor):
        xc = compute(x)
        p = _horner(xc, numerator.to(xc.dtype).unbind(-1))
        q = _horner(xc, denominator.to(xc.dtype).unbind(-1))
        if absolute:
            q.abs_().add_(1.0)
        elif floor is not None:
            q.clamp_min_(floor)
        return p.div_(q).to(result_dtype(x))

    @staticmethod
    def setup_context(ctx, inputs, output):
        x, numerator, denominator, absolute, floor = inputs
        ctx.save_for_backward(x, numerator, denominator)
        ctx.save_for_forward(x, numerator, denominator)
        ctx.absolute, ctx.floor = absolute, floor

    @staticmethod
    def jvp(ctx, x_t, numerator_t, denominator_t, absolute_t, floor_t):
        """Forward mode: ``dy = dP/D − P·D'(Q)·dQ/D²`` with ``dP = P'(x)dx + P_{da}(x)``."""
        x, numerator, denominator = ctx.saved_tensors
        xc = compute(x)
        tangent = _tangent_plain(
            xc, numerator.to(xc.dtype), denominator.to(xc.dtype), ctx.absolute, ctx.floor,
            *(None if t is None else t.to(xc.dtype) for t in (x_t, numerator_t, denominator_t)),
        )
        return tangent.to(result_dtype(x))

    @staticmethod
    def backward(ctx, grad_out):
        x, numerator, denominator = ctx.saved_tensors
        xc, g = compute(x), compute(grad_out)
        a, b = numerator.to(xc.dtype), denominator.to(xc.dtype)
        # The out-of-place form is differentiable (double backward, torch.func), and
        # under torch.compile Inductor fuses it better than the in-place matmul form.
        plain = torch.is_grad_enabled() or torch.compiler.is_compiling()
        backward = _backward_plain if plain else _backward_fast
        gx, ga, gb = backward(xc, g, a, b, ctx.absolute, ctx.floor, ctx.needs_input_grad)
        return (
            None if gx is None else gx.to(x.dtype),
            None if ga is None else ga.to(numerator.dtype),
            None if gb is None else gb.to(denominator.dtype),
            None,
            None,
        )

    @staticmethod
    def vmap(info, in_dims, x, numerator, denominator, absolute, floor):
        return _ratio_vmap(RatioFunction, info, in_dims, x, numerator, denominator, absolute,
                           floor)


class RatioCompiledFunction(RatioFunction):
    """:class:`RatioFunction` without forward mode: the variant ``torch.compile`` traces
    (Dynamo refuses a custom ``jvp``)."""

    jvp = staticmethod(torch.autograd.Function.jvp)

    @staticmethod
    def vmap(info, in_dims, x, numerator, denominator, absolute, floor):
        return _ratio_vmap(RatioCompiledFunction, info, in_dims, x, numerator, denominator,
                           absolute, floor)


def _ratio_vmap(function, info, in_dims, x, numerator, denominator, absolute, floor):
    x_dim, a_dim, b_dim = in_dims[:3]
    if a_dim is None and b_dim is None:  # the batch is one more leading dim of x
        out = function.apply(x.movedim(x_dim, 0), numerator, denominator, absolute, floor)
        return out, 0
    size = info.batch_size
    x = x.movedim(x_dim, 0) if x_dim is not None else x.expand(size, *x.shape)

    def batched(c: Tensor, dim: int | None) -> Tensor:
        c = c.movedim(dim, 0) if dim is not None else c.expand(size, *c.shape)
        lead = [1] * (x.dim() - 1 - (c.dim() - 2))  # broadcast over x's non-channel dims
        return c.reshape(size, *lead, *c.shape[1:])

    out = ratio_plain(x, batched(numerator, a_dim), batched(denominator, b_dim), absolute, floor)
    return out.to(result_dtype(x)), 0


KERNELS: dict[str, tuple[type[torch.autograd.Function], type[torch.autograd.Function]]] = {
    "rtanh": (RtanhFunction, RtanhCompiledFunction),
    "rsig": (RsigFunction, RsigCompiledFunction),
    "irelu": (IReLUFunction, IReLUCompiledFunction),
    "ratio": (RatioFunction, RatioCompiledFunction),
}
"""name → (the eager kernel, with ``jvp``; the kernel ``torch.compile`` traces, without)."""
