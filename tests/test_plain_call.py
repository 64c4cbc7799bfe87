"""The plain call as a new user meets it: what ``print(cert)`` says, what is shown while it
works, and that it runs in a plain script."""

from certify.roa.certificate import Certificate


def test_print_shows_the_certified_share_of_the_simulated_region():
    cert = Certificate(True, "by refinement", "roa", None, 1.0, ("x", "y"), None, area=2.5,
                       details={"simulated_area": 10.0})
    assert "area=2.5 of 10 simulated (25%)" in repr(cert)
    refused = Certificate(False, "no", "roa", None, None, ("x", "y"), None,
                          details={"simulated_area": 10.0})
    assert "simulated" not in repr(refused)
