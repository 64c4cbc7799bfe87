"""Certificates near the boundary of the PSD cone (docs/sos.md, "Validated bounds"): the
one shifted solve ``Q = Q' + εI`` (:mod:`.shift`) and facial reduction when every Gram
matrix is singular (:mod:`.facial`)."""
