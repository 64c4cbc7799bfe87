"""Sum-of-Squares certificates for (rational) neural-network feedback loops."""

from certify import errors

__all__ = ["errors"]
