"""Semi-algebraic sets: the common currency between exported networks, plants' regions
and SOS programs (the paper's ``{x : g(x) ≥ 0, h(x) = 0}``)."""

from certify.sets.semialgebraic import SemialgebraicSet, box_inequalities

__all__ = ["SemialgebraicSet", "box_inequalities"]
