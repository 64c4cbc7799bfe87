"""Scripts that reproduce the paper's results; ``python -m examples.demo`` runs them all."""
