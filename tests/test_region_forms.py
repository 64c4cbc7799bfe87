"""The region forms of docs/api.md: a mapping {state: (lo, hi)}, a sequence of (lo, hi) pairs
in the order of the plant's states, and the errors of a flat list or a misspelt state."""

import pytest

import certify
from certify.benchmarks import load_controller
from certify.errors import DimensionError
from certify.loops import plants
from certify.loops.polynomial_model import box_pairs

STATES = ("theta", "omega")


def test_the_pair_forms_give_the_same_box():
    as_dict = box_pairs({"theta": (-0.3, 0.3), "omega": (-0.6, 0.6)}, STATES, "region")
    as_pairs = box_pairs([(-0.3, 0.3), (-0.6, 0.6)], STATES, "region")
    assert as_dict == as_pairs == {"theta": (-0.3, 0.3), "omega": (-0.6, 0.6)}


@pytest.mark.parametrize("region, words", [
    ([-0.3, 0.3, -0.6, 0.6], ["flat list", "[(-0.3, 0.3), (-0.6, 0.6)]"]),
    ({"theta": (-0.3, 0.3), "omgea": (-0.6, 0.6)}, ["'omgea'", "did you mean 'omega'",
                                                     "('theta', 'omega')"]),
    ({"x": (-0.3, 0.3)}, ["'x' is not a state", "('theta', 'omega')"]),
    ([(-0.3, 0.3)], ["1 intervals", "2 states"]),
    ({"theta": (-0.3, 0.3, 1.0), "omega": (-0.6, 0.6)}, ["'theta'", "pair (lo, hi)"]),
    ("theta", ["got 'theta'"]),
])
def test_bad_regions_name_the_offending_piece(region, words):
    with pytest.raises(DimensionError) as info:
        box_pairs(region, STATES, "region")
    for w in words:
        assert w in str(info.value)


@pytest.mark.parametrize("method", ["auto", "single"])
def test_certify_takes_a_sequence_of_pairs(method):
    net = load_controller("paper-pendulum-tanh")
    opts = certify.CertifyOptions(method=method, verbose=False)
    cert = certify.certify(net, plants.pendulum(), task="roa",
                           region=[(-0.3, 0.3), (-0.6, 0.6)], options=opts)
    assert cert.certified, cert.reason
    assert cert.box == {"theta": (-0.3, 0.3), "omega": (-0.6, 0.6)}


@pytest.mark.parametrize("region, words", [
    ([-0.3, 0.3, -0.6, 0.6], ["flat list"]),
    ({"theta": (-0.3, 0.3), "omgea": (-0.6, 0.6)}, ["did you mean 'omega'", "the states are"]),
])
@pytest.mark.parametrize("method", ["auto", "single"])
def test_certify_refuses_bad_regions_clearly(region, words, method):
    net = load_controller("paper-pendulum-tanh")
    with pytest.raises(DimensionError) as info:
        certify.certify(net, plants.pendulum(), task="roa", region=region,
                        options=certify.CertifyOptions(method=method))
    for w in words:
        assert w in str(info.value)
