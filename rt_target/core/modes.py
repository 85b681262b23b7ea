"""Naming the lateral-directional modes among a model's continuous-time eigenvalues."""

from __future__ import annotations

from itertools import permutations

import numpy as np

from rt_target.core import thesis

MODES = ("dutch_roll", "roll", "spiral")
_IMAG_TOL = 1e-9


def label_modes(eigenvalues) -> dict[str, complex]:
    """{'dutch_roll': upper complex root, 'roll': fastest real root, 'spiral': slowest real root}.

    A 4-state model normally has one oscillatory pair and two real roots. When the roots
    are not of that shape (a noisy model can have four real roots, or its roll and spiral
    roots can merge into a second pair), the three modes take the three distinct roots
    (one per conjugate pair, upper half plane) that together lie nearest to their Table
    4.4 values, by relative distance. With fewer than three such roots, a mode may share
    a root with another mode (e.g. roll and spiral both named after a merged pair).
    """
    lam = np.asarray(eigenvalues, dtype=complex).ravel()
    pairs = [z for z in lam if z.imag > _IMAG_TOL]
    reals = sorted((complex(z.real, 0.0) for z in lam if abs(z.imag) <= _IMAG_TOL), key=lambda z: z.real)
    if len(pairs) == 1 and len(reals) == 2:
        return {"dutch_roll": pairs[0], "roll": reals[0], "spiral": reals[1]}
    candidates = [z for z in lam if z.imag >= -_IMAG_TOL]
    if not candidates:
        raise ValueError("no eigenvalues to label")
    refs = [thesis.EIGENVALUES_TABLE_4_4[m] for m in MODES]

    def cost(choice) -> float:
        return sum(abs(z - ref) / abs(ref) for z, ref in zip(choice, refs))

    if len(candidates) >= len(MODES):
        best = min(permutations(candidates, len(MODES)), key=cost)
    else:
        best = tuple(min(candidates, key=lambda z, ref=ref: abs(z - ref) / abs(ref)) for ref in refs)
    return dict(zip(MODES, best))
