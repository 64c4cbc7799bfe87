"""Certificate.save / certify.load: a versioned JSON record that round-trips, and a loaded
certificate that is re-proved from its saved V (a tampered one is not)."""

from __future__ import annotations

import json
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

import certify
from certify.benchmarks import load_controller
from certify.errors import InvalidParameterError
from certify.loops import plants
from certify.roa.level_set import quadratic_area
from certify.roa.refine import RefineOptions

BOX = {"theta": (-0.3, 0.3), "omega": (-0.6, 0.6)}


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory):
    net, plant = load_controller("paper-pendulum-tanh"), plants.pendulum()
    cert = certify.certify(net, plant, task="roa", region=BOX,
                           options=certify.CertifyOptions(method="single"))
    assert cert.certified
    path = cert.save(tmp_path_factory.mktemp("cert") / "roa.json")
    return cert, path, net, plant


def test_the_file_is_a_versioned_record_with_exact_coefficients(saved) -> None:
    cert, path, _, _ = saved
    d = json.loads(path.read_text())
    assert d["format"] == "certify.certificate" and d["version"] == 1
    assert [Fraction(c) for c in d["V_centered"]["coefficients"]] == \
        [Fraction(float(c)) for c in cert.details["V_centered"].coeffs]
    assert d["options"]["lyapunov_degree"] == 2 and d["gamma"] == cert.gamma
    assert {"plant", "controller", "versions", "validation"} <= set(d)
    assert d["validation"]["lyapunov"]["validated"] is True
    assert len(d["controller"]["fingerprint"]) == 64 and "torch" in d["versions"]


def test_load_round_trips_and_revalidates(saved) -> None:
    cert, path, net, plant = saved
    back = certify.load(path, plant=plant, controller=net)
    assert back.certified and back.details["revalidation"]["ok"]
    assert back.gamma == cert.gamma and back.V == cert.V and back.box == cert.box
    z = np.random.default_rng(0).uniform([-0.3, -0.6], [0.3, 0.6], (500, 2))
    assert np.array_equal(back.contains(z), cert.contains(z))
    assert len(back.check(200)) == 0
    only = certify.load(path)  # without plant and controller: read, not re-proved
    assert "revalidation" not in only.details and np.array_equal(only.contains(z),
                                                                 cert.contains(z))


def test_a_tampered_level_is_not_revalidated(saved, tmp_path: Path) -> None:
    _, path, net, plant = saved
    d = json.loads(path.read_text())
    d["gamma"] = 50.0  # {V ≤ 50} is far outside the box
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(d))
    back = certify.load(bad, plant=plant, controller=net)
    assert not back.certified  # the area of {V ≤ 50} ∩ box no longer matches, or the proof
    assert "re-validation failed" in back.reason or '"area"' in back.reason
    loaded = certify.load(bad, plant=plant, controller=net, check=False)
    exact = quadratic_area(loaded.details["V_centered"], tuple(loaded.box), 50.0)
    d["area"] = exact if exact is not None else loaded.estimate_size()  # consistent with γ
    bad.write_text(json.dumps(d))  # so that re-validation itself must refuse γ = 50
    back = certify.load(bad, plant=plant, controller=net)
    assert not back.certified and "re-validation failed" in back.reason


def test_wrong_inputs_are_refused(saved, tmp_path: Path) -> None:
    _, path, _, plant = saved
    with pytest.raises(InvalidParameterError, match="controller passed to load is not"):
        certify.load(path, plant=plant, controller=load_controller("paper-pendulum-rtanh"))
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(InvalidParameterError, match="not a saved certificate"):
        certify.load(other)
    d = json.loads(path.read_text())
    d["version"] = 99
    other.write_text(json.dumps(d))
    with pytest.raises(InvalidParameterError, match="format version 99"):
        certify.load(other)


@pytest.fixture(scope="module")
def refined(tmp_path_factory: pytest.TempPathFactory):
    net, plant = load_controller("paper-pendulum-tanh"), plants.pendulum()
    opts = certify.CertifyOptions(method="refine", refine=RefineOptions(lyapunov_degree=2, grid=8,
                                                       samples=400, cegis_rounds=0))
    cert = certify.certify(net, plant, task="roa", region=BOX, options=opts)
    assert cert.certified and cert.proof is not None, cert.reason
    path = cert.save(tmp_path_factory.mktemp("cert") / "refined.json")
    return cert, path, net, plant


def test_a_refined_certificate_round_trips_with_its_proof(refined) -> None:
    cert, path, net, plant = refined
    back = certify.load(path, plant=plant, controller=net)
    assert back.certified and back.details["revalidation"]["ok"], back.reason
    assert back.gamma == cert.gamma and back.V == cert.V
    assert back.details["options"]["method"] == "refine"
    z = np.random.default_rng(1).uniform([-0.3, -0.6], [0.3, 0.6], (500, 2))
    assert np.array_equal(back.contains(z), cert.contains(z))


def test_a_refined_certificate_claims_only_its_proof(refined, tmp_path: Path) -> None:
    _, path, net, plant = refined
    d = json.loads(path.read_text())
    d["gamma"] = 2 * d["gamma"]  # the proof still holds, for the smaller level only
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(d))
    back = certify.load(bad, plant=plant, controller=net)
    assert not back.certified and "not the proof's" in back.reason


def test_sample_fills_a_set_of_a_millionth_of_the_box(caplog) -> None:
    """Rejection batches grow with the acceptance seen: a ball of radius 0.25 in [−1, 1]⁶
    (2·10⁻⁵ of the box) yields all 200 states asked for; a set too small for ``max_draws``
    yields what it found and says so."""
    from certify.roa.certificate import Certificate

    class Ball:
        box = {f"z{i}": (-1.0, 1.0) for i in range(6)}
        radius = 0.25

        def contains(self, z):
            return np.linalg.norm(z, axis=1) <= self.radius

    z = Certificate.sample(Ball(), 200, seed=1)
    assert z.shape == (200, 6) and np.linalg.norm(z, axis=1).max() <= 0.25
    tiny = Ball()
    tiny.radius = 0.05
    z = Certificate.sample(tiny, 10, seed=1, max_draws=1_000_000)
    assert len(z) < 10 and "of 10 states of the certified set" in caplog.text
