"""The operator rules: one table of per-module-type rules in every mode
(:mod:`~certify.bounds.rules.table`), the built-in rows (:mod:`~certify.bounds.rules.builtin`,
registered when :mod:`certify.bounds` is imported) and the exact evaluation of a network
(:mod:`~certify.bounds.rules.exact`)."""
