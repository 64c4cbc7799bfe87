"""The quadratic V chosen on the controller's affine piece (certify.roa.refine.piece_shape):
the ellipsoid it proves is larger than Lemma L's V's, and it is judged by an exact map
written here in numpy (a 3-state loop with an actuator lag and two saddles)."""

import math

import numpy as np
import pytest
import sympy
import torch
from scipy.optimize import brentq
from torch import nn

from certify.loops.plant import Plant
from certify.poly.polynomial import variables
from certify.roa.refine import RefineOptions, refined_roa
from certify.roa.refine.cell_bounds import LoopBounds
from certify.roa.refine.expressions import ExactPolynomial
from certify.roa.refine.local import local_certificate
from certify.roa.refine.piece_level import KIND, piece_certificate
from certify.roa.refine.piece_shape import piece_shape
from certify.roa.refine.s_procedure import ellipsoid_volume
from certify.roa.refine.user_candidate import user_candidate

K = (-3.875, -3.875, -1.375)  # the linearisation's LQR gain, rounded


def _lag_loop() -> tuple[nn.Sequential, Plant]:
    """θ⁺ = θ + 0.1ω, ω⁺ = ω + 0.1(sin θ + 2θ³ + τ), τ⁺ = τ + 0.2(u − τ) with
    u = relu(a + 1)/2 − relu(1 − a)/2 = a on |a| < 1, a = K·z: saddles at θ ≈ ±0.59 inside
    the piece bound the true region of attraction."""
    lin1 = nn.Linear(3, 2, dtype=torch.float64)
    lin2 = nn.Linear(2, 1, bias=False, dtype=torch.float64)
    k = torch.tensor(K, dtype=torch.float64)
    with torch.no_grad():
        lin1.weight.copy_(torch.stack([k, -k]))
        lin1.bias.fill_(1.0)
        lin2.weight.copy_(torch.tensor([[0.5, -0.5]]))
    th, om, ta, u = sympy.symbols("theta omega tau u")
    h = sympy.Rational(1, 10)
    plant = Plant((th, om, ta), (u,), [th + h * om, om + h * (sympy.sin(th) + 2 * th**3 + ta),
                                       ta + 2 * h * (u - ta)], time="discrete",
                  region={s: (-2.0, 2.0) for s in ("theta", "omega", "tau")})
    return nn.Sequential(lin1, nn.ReLU(), lin2).eval(), plant


def _step(z: np.ndarray, model: nn.Module) -> np.ndarray:
    with torch.no_grad():
        u = model(torch.from_numpy(z)).numpy()[:, 0]
    th, om, ta = z.T
    return np.stack([th + 0.1 * om, om + 0.1 * (np.sin(th) + 2 * th**3 + ta),
                     ta + 0.2 * (u - ta)], axis=1)


def _saddle() -> np.ndarray:
    """The fixed point with θ > 0 on the piece: ω = 0, τ = a = K·z, sin θ + 2θ³ + τ = 0."""
    tau = K[0] / (1 - K[2])  # τ = K₀θ + K₂τ, per unit θ
    th = brentq(lambda t: math.sin(t) + 2 * t**3 + tau * t, 0.1, 1.5)
    return np.array([th, 0.0, tau * th])


@pytest.mark.slow
def test_the_plain_call_rests_on_the_chosen_v_and_its_claim_holds_in_the_exact_map():
    """Lemma L's V proves an ellipsoid of 0.27 on the piece; the V chosen there proves more
    than three times that, the claim leaves the saddles out, is invariant and converges."""
    model, plant = _lag_loop()
    box = plant.region.boxes
    states = tuple(plant.states)
    probe = LoopBounds(model, plant, ExactPolynomial.from_dict(states, {}), box, None, 0.0, {})
    loc = local_certificate(probe, box, exact=True)
    first = piece_certificate(model, plant, loc.V, box)
    assert not isinstance(first, str), first
    # few cells beyond the root grid: the cells are tested elsewhere, the piece's V here
    cert = refined_roa(model, plant, options=RefineOptions(candidate="local", max_cells=6000))
    assert cert.certified, cert.reason
    assert cert.proof.local_kind == KIND and cert.proof.V_loc != loc.V
    assert ellipsoid_volume(cert.proof.V_loc, cert.proof.gamma_loc) > \
        3 * ellipsoid_volume(loc.V, first.gamma)
    assert cert.volume >= ellipsoid_volume(cert.proof.V_loc, cert.proof.gamma_loc)
    s = _saddle()
    assert abs(np.dot(K, s)) < 1 and np.allclose(_step(s[None], model), s)  # on the piece
    assert not cert.contains(np.array([s, -s])).any()
    z = cert.sample(2000, seed=0)
    for _ in range(600):
        z = _step(z, model)
        assert cert.contains(z).all()  # the claimed set is invariant
    assert np.abs(z).max() < 1e-6
    ok, why = cert.proof.verify(model, plant)
    assert ok, why


def test_no_shape_where_v_does_not_decrease_at_the_linearisation():
    model, plant = _lag_loop()
    th, om, ta = variables("theta omega tau")
    V = user_candidate(th**2 + om**2 + ta**2, ("theta", "omega", "tau"))
    assert "does not decrease" in piece_certificate(model, plant, V, plant.region.boxes)
    assert piece_shape(model, plant, V, plant.region.boxes) is None
