"""DMDc solved by instrumental variables, so that measurement noise in the regressors no
longer biases the discovered A and B (the noise-robust option, `regression =
"instrumental_variables"`).

Why: least squares (the pseudo-inverse of eq 2.11) takes the regressors Omega = [X; U] as
exact. With noisy measured states it shrinks A towards zero and drags the other columns
with it (the errors-in-variables bias): at high noise the default DMDc's roll eigenvalue is
off by ~45 % on average. An instrument is a variable correlated with the regressors but not
with their noise. The regressors `lag` = 2 samples earlier are one: the 1 kHz rows the
instrument of interval [t_k, t_k+1] is built from ([t_k-2, t_k-1]) and the rows of the
regressor and of x_k+1 are disjoint, the sensor noise is white at 1 kHz, and the
conditioning filters' memory (~35 ms) leaves ~5 % correlation at 0.1 s and none at 0.2 s.
The measured deflections carry no noise while the loop is open (training, validation):
there they are their own, strongest, instruments; rows marked `lagged` (derived from the
measured states, or inputs once a controller feeds noisy measurements back) are lagged.

    G = X' Z^T (Omega Z^T)^-1         over the pairs k = lag .. m-2

Nothing is tuned (no noise level, no threshold); the price is some variance. With rank r
the r largest singular values of Omega Z^T (rows scaled to unit RMS) are kept.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dmdc_node.dmdc import RELATIVE_RANK_TOLERANCE, Dmdc, DmdcDataError

INSTRUMENT_LAG = 2  # samples: the smallest lag whose 1 kHz rows are disjoint from the regressor's


def instruments(omega: np.ndarray, lagged: Sequence[bool], lag: int = INSTRUMENT_LAG) -> np.ndarray:
    """Z for the columns lag.. of omega: lagged rows from `lag` columns earlier, others as they are."""
    omega = np.asarray(omega, dtype=float)
    lagged = np.asarray(lagged, dtype=bool)
    if lagged.shape != (omega.shape[0],):
        raise ValueError(f"lagged has {lagged.size} entries: need one per row of Omega ({omega.shape[0]})")
    if not (isinstance(lag, int) and lag >= 1):
        raise ValueError(f"lag = {lag!r}: must be a whole number of samples >= 1")
    z = omega[:, lag:].copy()
    z[lagged] = omega[lagged, :-lag]
    return z


def instrumental_solve(x_next: np.ndarray, omega: np.ndarray, z: np.ndarray, rank: int = 0) -> np.ndarray:
    """G = X' Z^T (Omega Z^T)^-1 with Omega's rows scaled to unit RMS for the solve (units
    differ by 1e4 between a rate and beta^3); `rank` > 0 truncates the moment matrix."""
    scale = np.sqrt(np.mean(omega**2, axis=1))
    if np.any(scale == 0):
        raise DmdcDataError(f"Omega row {int(np.argmin(scale))} is zero in every pair: nothing to identify it from")
    moments = (omega / scale[:, None]) @ (z / scale[:, None]).T / omega.shape[1]
    u, s, vh = np.linalg.svd(moments)
    r = rank or s.size
    if s[r - 1] <= RELATIVE_RANK_TOLERANCE * s[0]:
        raise DmdcDataError(
            f"the instruments do not determine G: Omega Z^T has numerical rank below {r} "
            f"(smallest/largest singular value {s[-1] / s[0]:.1e}); excite the inputs independently, or set a rank"
        )
    cross = x_next @ (z / scale[:, None]).T / omega.shape[1]
    inverse = vh[:r].T @ np.diag(1.0 / s[:r]) @ u[:, :r].T
    return cross @ inverse / scale[None, :]


class InstrumentalDmdc(Dmdc):
    """`Dmdc` with G solved by instrumental variables; the same refusals, attributes and
    `predict`. Snapshots must be consecutive in time (the instruments are earlier columns).

    `lagged_inputs`: per input row, True if it is noisy (derived from measured states, or a
    closed-loop input) and instrumented by its lagged value; states are always lagged.
    """

    def __init__(
        self,
        rank: int = 0,
        state_names: Sequence[str] | None = None,
        input_names: Sequence[str] | None = None,
        lagged_inputs: Sequence[bool] | None = None,
        lag: int = INSTRUMENT_LAG,
    ):
        super().__init__(rank, state_names, input_names)
        self.lagged_inputs = None if lagged_inputs is None else tuple(bool(v) for v in lagged_inputs)
        self.lag = lag

    def fit(self, X, U, X_next=None) -> "InstrumentalDmdc":
        X = np.asarray(X, dtype=float)
        U = np.atleast_2d(np.asarray(U, dtype=float))
        if X_next is None:
            X, X_next = X[:, :-1], X[:, 1:]
        X_next = np.asarray(X_next, dtype=float)
        if X_next.shape != X.shape or U.shape[1] != X.shape[1]:
            raise DmdcDataError(f"X {X.shape}, X' {X_next.shape} and U {U.shape} must have one column per pair")
        lagged_inputs = self.lagged_inputs if self.lagged_inputs is not None else (True,) * U.shape[0]
        if len(lagged_inputs) != U.shape[0]:
            raise ValueError(f"lagged_inputs has {len(lagged_inputs)} entries for {U.shape[0]} input rows")
        n = X.shape[0]
        # The plain fit runs every refusal (finite data, enough pairs, excitation, rank of Omega).
        super().fit(X[:, self.lag :], U[:, self.lag :], X_next[:, self.lag :])
        omega = np.vstack([X, U])
        z = instruments(omega, (True,) * n + tuple(lagged_inputs), self.lag)
        G = instrumental_solve(X_next[:, self.lag :], omega[:, self.lag :], z, self.rank)
        self._A, self._B = G[:, :n], G[:, n:]
        return self

    def fit_segments(self, segments) -> "InstrumentalDmdc":
        """Fit from several runs of consecutive snapshots (the data between gaps): each
        segment (X, U, X') gives its pairs from its own `lag`-th on, instrumented within it."""
        omegas, zs, nexts = [], [], []
        n = None
        for X, U, X_next in segments:
            X, U, X_next = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (X, U, X_next))
            if X.shape[1] <= self.lag:
                continue
            n = X.shape[0]
            lagged_inputs = self.lagged_inputs if self.lagged_inputs is not None else (True,) * U.shape[0]
            omega = np.vstack([X, U])
            omegas.append(omega[:, self.lag :])
            zs.append(instruments(omega, (True,) * n + tuple(lagged_inputs), self.lag))
            nexts.append(X_next[:, self.lag :])
        if not omegas:
            raise DmdcDataError(f"no run of more than {self.lag} consecutive snapshots to instrument")
        omega, z, x_next = np.hstack(omegas), np.hstack(zs), np.hstack(nexts)
        super(InstrumentalDmdc, self).fit(omega[:n], omega[n:], x_next)  # every refusal, as in `fit`
        G = instrumental_solve(x_next, omega, z, self.rank)
        self._A, self._B = G[:, :n], G[:, n:]
        return self
