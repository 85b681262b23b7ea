"""Naming the lateral-directional modes among a model's continuous-time eigenvalues."""

from __future__ import annotations

import numpy as np

from rt_target import thesis

MODES = ("dutch_roll", "roll", "spiral")


def label_modes(eigenvalues) -> dict[str, complex]:
    """{'dutch_roll': upper complex root, 'roll': fastest real root, 'spiral': slowest real root}.

    A 4-state model has one oscillatory pair and two real roots; when the roots are
    not of that shape (a noisy model can have four real ones), each mode takes the
    unused root nearest to its Table 4.4 value instead.
    """
    lam = np.asarray(eigenvalues, dtype=complex)
    pairs = [z for z in lam if z.imag > 1e-9]
    reals = sorted((z for z in lam if abs(z.imag) <= 1e-9), key=lambda z: z.real)
    if len(pairs) == 1 and len(reals) == 2:
        return {"dutch_roll": pairs[0], "roll": reals[0], "spiral": reals[1]}
    remaining = [z for z in lam if z.imag >= -1e-9]
    labelled = {}
    for mode in MODES:
        ref = thesis.EIGENVALUES_TABLE_4_4[mode]
        best = min(remaining, key=lambda z: abs(z - ref))
        labelled[mode] = best
        remaining.remove(best)
        if not remaining:
            break
    return labelled
