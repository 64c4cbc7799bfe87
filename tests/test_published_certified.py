"""The published 4- and 6-state loops through the plain call, judged by their true maps
written out in numpy (tests/published_maps.py), not the library's simulator
(docs/certify.md, "Published controllers")."""

import numpy as np
import pytest
import torch

import certify
from certify.benchmarks import load_published
from tests.published_maps import cartpole_step, pvtol_step


def _converges(z: np.ndarray, net: torch.nn.Module, steps: int = 3000) -> np.ndarray:
    """Which states of ``z`` converge to within 1e-6 of the origin under the cart-pole's
    true map without leaving [−1, 1]⁴."""
    z = z.copy()
    for _ in range(steps):
        with torch.no_grad():
            F = np.clip(net(torch.from_numpy(z)).numpy()[:, 0], -30.0, 30.0)
        z = cartpole_step(z, F)
        z[np.abs(z).max(axis=1) > 1.0] = np.nan
    return np.nan_to_num(np.abs(z).max(axis=1), nan=np.inf) < 1e-6


@pytest.mark.slow
@pytest.mark.exhaustive  # `make soundness` (about 4 CPU-minutes); bench/external.py measures it
def test_the_cartpole_baseline_is_certified_beyond_their_set() -> None:
    """Their {V_nn ≤ 4.915} has volume 0.042 in [−1, 1]⁴; the plain call proves more, and
    every sampled state of the claim converges in the true map."""
    pub = load_published("nlc-cartpole")
    cert = certify.certify(pub.model, pub.plant, task="roa", region=pub.box)
    assert cert.certified, cert.reason
    assert cert.volume >= 0.042
    z = cert.sample(500, seed=5)
    assert bool((np.abs(z) <= 1.0).all())
    assert bool(_converges(z, pub.model).all())
    ok, why = cert.proof.verify(pub.model, pub.plant)
    assert ok, why


@pytest.mark.slow
@pytest.mark.exhaustive  # `make soundness` (about 12 minutes); bench/external.py measures it
def test_the_pvtol_plain_call_proves_more_than_their_ellipsoid() -> None:
    """Their {V ≤ 0.644104} has volume 0.00295 in [−1, 1]⁶; the plain call proves more (the
    quadratic V chosen on the controller's affine piece), every sampled state of the claim
    converges in their map written out in numpy, and ``verify()`` re-proves it."""
    pub = load_published("yang2024-pvtol")
    cert = certify.certify(pub.model, pub.plant, task="roa", region=pub.box)
    assert cert.certified, cert.reason
    assert cert.volume >= 0.00295
    z = cert.sample(300, seed=5)
    for _ in range(3000):
        with torch.no_grad():
            u = pub.model(torch.from_numpy(z)).numpy()
        z = pvtol_step(z, np.clip(u + 19.6, 0.0, 39.2))
        assert bool((np.abs(z) <= 1.0).all())
    assert np.abs(z).max() < 1e-6
    ok, why = cert.proof.verify(pub.model, pub.plant)
    assert ok, why
