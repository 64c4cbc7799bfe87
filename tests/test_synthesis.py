"""certify.synthesize: the sound synthesis proves what the paper's programs assume, and the
paper's programs are reproduced and refused (paper, section "Recovering Stabilising
Controllers using Sum of Squares")."""

import numpy as np
import pytest
import sympy
import torch

import certify
from certify import plants
from certify.errors import SynthesisError
from certify.synthesis import synthesize
from certify.synthesis.analysis import denominators
from torch_ratnn import RefinedRationalController

EPS = 0.01

SINGLE = certify.CertifyOptions(method="single")  # one SOS program (docs/certify.md)


def _region_samples(box: dict, n: int, region, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo = np.array([b[0] for b in box.values()])
    hi = np.array([b[1] for b in box.values()])
    z = lo + (hi - lo) * rng.random((4 * n, len(lo)))
    return z[region.contains(z, tol=0.0)][:n]


def _in_certified_set(cert, z: np.ndarray) -> np.ndarray:
    x = cert.model.lift(z)
    cols = {v: x[:, i] for i, v in enumerate(cert.model.states)}
    return np.asarray(cert.V.evaluate({v: cols[v] for v in cert.V.vars})) <= cert.gamma


def _check_sound(module, cert, plant, n_samples=10_000, seconds=10.0):
    """Every proving solve validated; on region samples D ≥ ε and |u| ≤ u_max; every
    simulated trajectory from the certified set converges."""
    assert cert.certified, cert.reason
    assert cert.solutions and all(s.validated for s in cert.solutions.values())
    assert isinstance(module, torch.nn.Sequential)
    z = _region_samples(cert.box, n_samples, cert.region)
    assert len(z) >= 0.3 * n_samples
    zt = torch.as_tensor(z)
    with torch.no_grad():
        q = denominators(module, zt).numpy()
        u = module(zt).numpy()
    assert q.min() >= EPS * (1 - 1e-9)
    u_max = plant.input_saturation[0][1]
    assert np.abs(u).max() <= u_max * (1 + 1e-9)
    start = z[_in_certified_set(cert, z)][:200]
    assert len(start) >= 20
    traj = plant.simulate(module, start, int(seconds / 0.01), dt=0.01).numpy()
    assert np.isfinite(traj).all()
    assert np.abs(traj[:, -1]).max() < 1e-2
    return z


@pytest.fixture(scope="module")
def one_d():
    plant = plants.one_dimensional()
    module, cert = synthesize(plant, region={"z": (-9.5, 9.5)}, samples=2000, simulations=50,
                              progress=False)
    return plant, module, cert


def test_sound_one_dimensional(one_d):
    plant, module, cert = one_d
    _check_sound(module, cert, plant)
    assert cert.gamma > 0 and cert.task == "synthesis"
    report = cert.details["synthesis"]
    assert report.alpha > 0 and report.analysis.saturation_exceeded == 0


@pytest.mark.slow
def test_sound_three_dimensional():
    plant = plants.three_dimensional()
    module, cert = synthesize(plant, num_degree=3, den_degree=2, max_iterations=2,
                              samples=2000, simulations=50, progress=False)
    _check_sound(module, cert, plant)


def test_refuses_a_plant_the_saturation_cannot_stabilise():
    """ż = z + u, |u| ≤ 1 on |z| ≤ 2: at z = 2, ż ≥ 1 for every admissible u."""
    z, u = sympy.symbols("z u")
    plant = certify.Plant((z,), (u,), [z + u], region={"z": (-2.0, 2.0)},
                          input_saturation=(-1.0, 1.0))
    module, cert = synthesize(plant, max_iterations=1, progress=False)
    assert not cert.certified
    assert "infeasible" in cert.reason or "not validated" in cert.reason


def test_paper_rational_one_dimensional_not_certified():
    plant = plants.one_dimensional()
    module, cert = synthesize(plant, method="paper", samples=2000, simulations=20,
                              seconds=5.0, progress=False)
    assert not cert.certified
    assert "q ≠ 0 and |u| ≤ u_max are assumed" in cert.reason
    analysis = cert.details["synthesis"].analysis
    if analysis is not None:  # the program was solved: what it gives is reported
        assert ("|u| > u_max" in cert.reason) == (analysis.saturation_exceeded > 0)


def test_paper_refined_one_dimensional_is_degenerate():
    """Free denominators: the output denominator is forced to ∂V/∂z·g, zero at z = 0."""
    plant = plants.one_dimensional()
    net = RefinedRationalController(1, 1, 1, num_degree=3, den_degree=2, denominator="free")
    module, cert = synthesize(plant, net, method="paper", denominators="free", samples=2000,
                              simulations=20, seconds=5.0, progress=False)
    assert not cert.certified
    assert module is net
    assert "the denominator vanishes at the equilibrium" in cert.reason
    with torch.no_grad():
        q0 = denominators(net, torch.zeros(1, 1, dtype=torch.float64))
    assert q0.abs().min() < 1e-6


def test_synthesised_controller_exports(one_d):
    plant, module, cert = one_d
    network = certify.export(module, {"z": (-9.5, 9.5)})
    assert network.output_vars
    z = np.linspace(-9.5, 9.5, 7)[:, None]
    with torch.no_grad():
        u = module(torch.as_tensor(z)).numpy()
    assert np.all(np.abs(u) <= 10.0)


@pytest.mark.slow
def test_recertified_by_certify():
    """A synthesised module (3-D, polynomial numerator, D ≡ 1), exported and certified by
    certify.certify itself, is certified again. (certify.certify's Positivstellensatz has
    no multiplier on the decrease condition, so it does not re-prove rational controllers
    at moderate degrees; see docs/synthesis.md.)"""
    plant = plants.three_dimensional()
    module, cert = synthesize(plant, num_degree=3, den_degree=0, max_iterations=2,
                              samples=1000, simulations=10, progress=False)
    assert cert.certified, cert.reason
    again = certify.certify(module, plant, task="roa", options=SINGLE)
    assert again.certified, again.reason
    z = _region_samples(again.box, 2000, cert.region)
    inside = again.contains(z)
    assert inside.any()
    traj = plant.simulate(module, z[inside][:50], 1000, dt=0.01).numpy()
    assert np.abs(traj[:, -1]).max() < 1e-2


def test_bad_input():
    with pytest.raises(SynthesisError, match="continuous-time"):
        synthesize(plants.pendulum(), region={"theta": (-1, 1), "omega": (-1, 1)})
    z, u = sympy.symbols("z u")
    cubic = certify.Plant((z,), (u,), [z + u**3], region={"z": (-1.0, 1.0)})
    with pytest.raises(SynthesisError, match="not affine in the input"):
        synthesize(cubic)
    net = RefinedRationalController(1, 1, 1, num_degree=1, den_degree=2, denominator="free")
    with pytest.raises(SynthesisError, match="unstable eigenvalue 1"):
        synthesize(plants.one_dimensional(), net)  # u = O(z²) cannot stabilise ż = z + u
    with pytest.raises(ValueError, match="method"):
        synthesize(plants.one_dimensional(), method="magic")


def test_refuses_a_decay_that_is_not_positive():
    """ż₁ = 0, ż₂ = −z₂ + u, |u| ≤ 1: z₁ cannot be steered, so no V decreases strictly.
    The search's best decay is ≈ 0 and the result must be refused; solve_ivp confirms that
    no trajectory with z₁(0) ≠ 0 converges."""
    from scipy.integrate import solve_ivp

    z1, z2, u = sympy.symbols("z1 z2 u")
    plant = certify.Plant((z1, z2), (u,), [sympy.Integer(0), -z2 + u],
                          region={"z1": (-1.0, 1.0), "z2": (-1.0, 1.0)},
                          input_saturation=(-1.0, 1.0))
    module, cert = synthesize(plant, samples=500, simulations=10, progress=False)
    assert not cert.certified
    assert "decay" in cert.reason and "α" in cert.reason
    assert not cert.details["synthesis"].alpha > 1e-6
    if module is not None:
        def rhs(t, z):
            with torch.no_grad():
                v = float(module(torch.as_tensor(z[None], dtype=torch.float64))[0, 0])
            return [0.0, -z[1] + float(np.clip(v, -1.0, 1.0))]
        for z0 in ([0.5, 0.2], [-0.3, -0.4]):
            sol = solve_ivp(rhs, (0.0, 20.0), z0, rtol=1e-8, atol=1e-10)
            assert abs(sol.y[0, -1] - z0[0]) < 1e-9  # z₁ stays: the origin is not reached


def _damped_pendulum():
    """A user's own pendulum without disturbances: m = 0.3, l = 0.8, damping 0.2, |u| ≤ 3."""
    th, om, u = sympy.symbols("theta omega u")
    m, ln, b, g = (sympy.Rational(v) for v in ("0.3", "0.8", "0.2", "9.81"))
    acc = (m * g * ln * sympy.sin(th) - b * om + u) / (m * ln**2)
    plant = certify.Plant((th, om), (u,), [om, sympy.expand(acc)],
                          region={"theta": (-0.5, 0.5), "omega": (-1.0, 1.0)},
                          input_saturation=(-3.0, 3.0))
    return plant, (float(m), float(ln), float(b), float(g))


@pytest.fixture(scope="module")
def pendulum_taylor():
    plant, consts = _damped_pendulum()
    module, cert = synthesize(plant, recast=False, num_degree=1, den_degree=0, samples=1000,
                              simulations=20, progress=False)
    return plant, consts, module, cert


def test_recast_false_without_disturbances(pendulum_taylor):
    """recast=False (sin θ = Taylor polynomial + a sector-bounded remainder) on a plant
    without disturbances certifies; trajectories of the true ODE (solve_ivp, sin θ itself)
    from the certified set stay in the region and converge."""
    from scipy.integrate import solve_ivp

    plant, (m, ln, b, g), module, cert = pendulum_taylor
    assert cert.certified, cert.reason
    assert cert.details["synthesis"].alpha > 1e-6 and cert.gamma > 0
    rng = np.random.default_rng(3)
    z = rng.uniform([-0.5, -1.0], [0.5, 1.0], (4000, 2))
    start = z[cert.contains(z)][:12]
    assert len(start) >= 12

    def rhs(t, s):
        with torch.no_grad():
            v = float(module(torch.as_tensor(s[None], dtype=torch.float64))[0, 0])
        assert abs(v) <= 3.0 * (1 + 1e-9)
        return [s[1], (m * g * ln * np.sin(s[0]) - b * s[1] + v) / (m * ln**2)]
    for z0 in start:
        sol = solve_ivp(rhs, (0.0, 30.0), z0, rtol=1e-8, atol=1e-10)
        assert np.all(np.abs(sol.y[0]) <= 0.5 + 1e-6) and np.all(np.abs(sol.y[1]) <= 1 + 1e-6)
        assert np.abs(sol.y[:, -1]).max() < 1e-3


def test_synthesis_certificates_plot(one_d, pendulum_taylor):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for cert in (one_d[2], pendulum_taylor[3]):
        ax = cert.plot(trajectories=3, steps=50, grid=40)
        assert ax.get_title().startswith("synthesis")
        plt.close(ax.figure)


@pytest.mark.parametrize("kw", [
    {"epsilon": 0.0}, {"epsilon": -1e-3}, {"epsilon": float("nan")}, {"epsilon": float("inf")},
    {"epsilon": 1e-300}, {"lyapunov_degree": 3}, {"lyapunov_degree": 0},
    {"max_iterations": 0}, {"coefficient_bound": -1.0}, {"multiplier_degree": -2},
    {"time_limit": 0.0}, {"seconds": float("nan")}])
def test_refuses_parameters_that_define_no_claim(kw):
    from certify.errors import InvalidParameterError

    name = next(iter(kw))
    with pytest.raises(InvalidParameterError, match=name):
        synthesize(plants.one_dimensional(), progress=False, **kw)


def test_time_limit_is_recorded():
    """A wall-clock limit is the user's explicit choice; when it stops the search, the
    report's history says so (the result is still proved or refused as usual)."""
    module, cert = synthesize(plants.one_dimensional(), region={"z": (-9.5, 9.5)},
                              time_limit=1e-9, samples=500, simulations=10, progress=False)
    history = cert.details["synthesis"].history
    assert history[-1] == {"step": "stopped", "reason": "time_limit=1e-09 s spent"}
    assert sum(h["step"] == "controller" for h in history) == 1
