"""Ready-made plants of the paper and of the published controllers it is compared with.

Physical constants are read as exact decimals (``"0.15"`` → 3/20), so 1/(m l²) = 80/3 is
the number the paper means; :meth:`certify.Plant.polynomial_model` brackets such
coefficients rigorously.
"""

from __future__ import annotations

from typing import Any

from certify.loops.plant import Plant
from certify.sets.semialgebraic import SemialgebraicSet

__all__ = ["pendulum", "pendulum_synthesis", "yin_pendulum", "yang_pendulum", "cartpole",
           "pvtol", "one_dimensional", "three_dimensional"]


def _q(x: Any):
    import sympy

    return sympy.Rational(str(x)) if isinstance(x, float) else sympy.sympify(x)


def _pendulum(m, l, mu, g, u_max, dt, time, name, region=None) -> Plant:  # noqa: E741
    import sympy

    th, om, u = sympy.symbols("theta omega u")
    m, l, mu, g = (_q(v) for v in (m, l, mu, g))  # noqa: E741
    acc = (m * g * l * sympy.sin(th) - mu * om + u) / (m * l**2)
    plant = Plant((th, om), (u,), [om, sympy.expand(acc)], time="continuous",
                  input_saturation=(-float(u_max), float(u_max)), name=name, region=region)
    if time == "continuous":
        return plant
    disc = plant.euler(_q(dt))
    disc.name = name
    return disc


def pendulum(m: float = 0.15, l: float = 0.5, mu: float = 0.5, g: float = 10,  # noqa: E741
             u_max: float = 1.0, dt: float = 0.2, time: str = "discrete") -> Plant:
    """The inverted pendulum of the paper's section "Rational Approximation of Tanh"
    (eq. (ipreachrational)): θ̈ = (m g l sin θ − μ θ̇ + sat(u))/(m l²), states (θ, ω = θ̇),
    Euler-discretised with Δt (``time="continuous"`` for the ODE)."""
    return _pendulum(m, l, mu, g, u_max, dt, time, "paper pendulum (analysis)")


def pendulum_synthesis(m: float = 0.15, l: float = 0.5, mu: float = 0.5,  # noqa: E741
                       g: float = 9.81, length_uncertainty: float = 0.1, w_max: float = 0.1,
                       u_max: float = 1.0) -> Plant:
    """The pendulum of the paper's section "Non-linear Inverted Pendulum" (continuous time):
    θ̇ = ω, ω̇ = g δ sin θ − (μ δ²/m) ω + (δ²/m) sat(u) + w with δ = 1/l uncertain,
    l ∈ [l − Δl, l + Δl] (the paper's constraint (1/0.4 − δ)(δ − 1/0.6) ≥ 0 for Δl = 0.1),
    and the disturbance |w| ≤ ``w_max``. ``polynomial_model()`` recasts sin θ, cos θ into
    states with sin² + cos² = 1, as the paper does."""
    import sympy

    th, om, u, d, w = sympy.symbols("theta omega u delta w")
    m, l, mu, g, dl = (_q(v) for v in (m, l, mu, g, length_uncertainty))  # noqa: E741
    acc = g * d * sympy.sin(th) - mu * d**2 / m * om + d**2 / m * u + w
    lo, hi = 1 / (l + dl), 1 / (l - dl)
    return Plant((th, om), (u,), [om, acc], time="continuous",
                 parameters={"delta": (float(lo), float(hi))},
                 disturbances={"w": (-float(w_max), float(w_max))},
                 input_saturation=(-float(u_max), float(u_max)),
                 name="paper pendulum (synthesis)")


def yin_pendulum(m: float = 0.15, l: float = 0.5, mu: float = 0.05, g: float = 10,  # noqa: E741
                 u_max: float = 0.7, dt: float = 0.02) -> Plant:
    """The pendulum of Yin, Seiler & Arcak (IEEE TAC 2022) that goes with
    ``certify.benchmarks.load_controller("yin2021-pendulum")``: Euler, Δt = 0.02,
    u saturated at ±0.7."""
    return _pendulum(m, l, mu, g, u_max, dt, "discrete", "Yin et al. pendulum")


def yang_pendulum(m: float = 0.15, l: float = 0.5, beta: float = 0.1,  # noqa: E741
                  g: float = 9.81, u_max: float = 6.0, dt: float = 0.05, box: float = 12.0
                  ) -> Plant:
    """The pendulum of Yang et al. (ICML 2024) that goes with
    ``certify.benchmarks.load_published("yang2024-pendulum")``: θ̈ = (m g l sin θ − β θ̇ +
    sat(u))/(m l²), explicit Euler with Δt = 0.05 (θ⁺ = θ + Δt θ̇), u clamped to ±6, region
    [−12, 12]²."""
    return _pendulum(m, l, beta, g, u_max, dt, "discrete", "Yang et al. pendulum",
                     region={"theta": (-box, box), "omega": (-box, box)})


def cartpole(g: float = 9.8, m_cart: float = 1.0, m_pole: float = 0.1, l: float = 1.0,  # noqa: E741
             f_max: float = 30.0, dt: float = 0.05, box: float = 1.0) -> Plant:
    """The cart-pole of the earlier method's baseline in Yang et al.'s repository
    (``baselines/nlc_discrete/cartpole.py``), states (x, ẋ, θ, θ̇), explicit Euler with
    Δt = 0.05, F clamped to ±30, region [−1, 1]⁴; the mass matrix inverted in closed form:
    ẍ = (F + m_p sin θ (l θ̇² − g cos θ))/q, θ̈ = (−F cos θ − m_p l θ̇² cos θ sin θ +
    (m_c + m_p) g sin θ)/(l q), q = m_c + m_p sin²θ (a rational term, q ≥ m_c)."""
    import sympy

    x, xd, th, thd, F = sympy.symbols("x x_dot theta theta_dot F")
    g, mc, mp, ln = (_q(v) for v in (g, m_cart, m_pole, l))
    q = mc + mp * sympy.sin(th) ** 2
    xdd = (F + mp * sympy.sin(th) * (ln * thd**2 - g * sympy.cos(th))) / q
    thdd = (-F * sympy.cos(th) - mp * ln * thd**2 * sympy.cos(th) * sympy.sin(th)
            + (mc + mp) * g * sympy.sin(th)) / (ln * q)
    region = {s: (-box, box) for s in ("x", "x_dot", "theta", "theta_dot")}
    plant = Plant((x, xd, th, thd), (F,), [xd, xdd, thd, thdd], time="continuous",
                  input_saturation=(-float(f_max), float(f_max)), region=region,
                  name="cart-pole (NLC baseline)")
    disc = plant.euler(_q(dt))
    disc.name = "cart-pole (NLC baseline)"
    return disc


def pvtol(m: float = 4.0, inertia: float = 0.0475, arm: float = 0.25, g: float = 9.8,
          dt: float = 0.05, box: float = 1.0) -> Plant:
    """The planar quadrotor (PVTOL) of Yang et al. (ICML 2024) that goes with
    ``certify.benchmarks.load_published("yang2024-pvtol")``: states (x, y, θ, ẋ, ẏ, θ̇),
    explicit Euler with Δt = 0.05 of ẋ_w = ẋ cos θ − ẏ sin θ, ẏ_w = ẋ sin θ + ẏ cos θ,
    θ̇, ẍ = ẏ θ̇ − g sin θ, ÿ = −ẋ θ̇ − g cos θ + (T₁ + T₂)/m, θ̈ = (T₁ − T₂)·arm/I (their
    ``PvtolDynamics``). The inputs are the rotor thrusts' deviations uᵢ = Tᵢ − m g/2 from
    the hover (so the equilibrium is the origin), clamped to ±m g/2 (their clamp of Tᵢ to
    [0, m g]); region [−1, 1]⁶."""
    import sympy

    s = sympy.symbols("x y theta x_dot y_dot theta_dot")
    x, y, th, xd, yd, thd = s
    u1, u2 = sympy.symbols("u1 u2")
    m, inertia, arm, g = (_q(v) for v in (m, inertia, arm, g))
    hover = m * g / 2
    c, sn = sympy.cos(th), sympy.sin(th)
    dyn = [xd * c - yd * sn, xd * sn + yd * c, thd, yd * thd - g * sn,
           -xd * thd - g * c + (u1 + u2 + 2 * hover) / m, (u1 - u2) * arm / inertia]
    region = {str(v): (-box, box) for v in s}
    plant = Plant(s, (u1, u2), dyn, time="continuous", region=region,
                  input_saturation=(-float(hover), float(hover)), name="PVTOL (Yang et al.)")
    disc = plant.euler(_q(dt))
    disc.name = "PVTOL (Yang et al.)"
    return disc


def one_dimensional(u_max: float = 10.0, z_max: float = 10.0) -> Plant:
    """ż = z + u with |u| ≤ 10 on |z| ≤ 10 (paper, section "One Dimensional System")."""
    import sympy

    z, u = sympy.symbols("z u")
    return Plant((z,), (u,), [z + u], region={"z": (-z_max, z_max)},
                 input_saturation=(-float(u_max), float(u_max)), name="paper 1-D system")


def three_dimensional(u_max: float = 10.0, radius: float = 1.0) -> Plant:
    """ż₁ = −z₁ + z₂ − z₃, ż₂ = −z₁(z₃ + 1) − z₂, ż₃ = −z₁ + u with |u| ≤ 10 on the ball
    1 − |z|² ≥ 0 (paper, section "Three Dimensional Non-linear System")."""
    import sympy

    z1, z2, z3, u = sympy.symbols("z1 z2 z3 u")
    from certify.poly.polynomial import variables

    p1, p2, p3 = variables("z1 z2 z3")
    r = float(radius)
    region = SemialgebraicSet(("z1", "z2", "z3"), inequalities=[r * r - p1**2 - p2**2 - p3**2],
                              boxes={v: (-r, r) for v in ("z1", "z2", "z3")},
                              inequality_labels=["region: ball"])
    return Plant((z1, z2, z3), (u,), [-z1 + z2 - z3, -z1 * (z3 + 1) - z2, -z1 + u],
                 region=region, input_saturation=(-float(u_max), float(u_max)),
                 name="paper 3-D system")
