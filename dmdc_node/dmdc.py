"""Dynamic Mode Decomposition with control (thesis sec. 2.1, docs/model.md section 6), PyDMD-style.

`Dmdc(rank).fit(X, U)` discovers x[k+1] = A x[k] + B u[k] from snapshots by the economy
SVD of Omega = [X; U]: G = [A B] = X' V S^-1 U*. Data that cannot identify a model raise
`DmdcDataError` naming the problem, so a garbage model is never returned.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rt_target.core.linear_model import LinearModel

# Omega's rows are scaled to unit RMS before its rank is judged, so that the test does not
# depend on units (a beta^3 regressor is ~1e-4 rad^3 beside rates of ~0.1 rad/s). Below this
# ratio of smallest to largest singular value the rows are taken as linearly dependent.
RELATIVE_RANK_TOLERANCE = 1e-9


class DmdcDataError(ValueError):
    """The snapshots cannot identify a model; the message names what is wrong with them."""


class NotFittedError(RuntimeError):
    """A `Dmdc` was used before `fit`."""


class Dmdc:
    """DMDc with an optional truncation rank (0: keep every singular value).

    Snapshots are columns, as in the thesis: X is (n, m) states, U is (l, m - 1) inputs.
    """

    def __init__(
        self, rank: int = 0, state_names: Sequence[str] | None = None, input_names: Sequence[str] | None = None
    ):
        if isinstance(rank, bool) or not isinstance(rank, (int, np.integer)) or rank < 0:
            raise ValueError(f"rank = {rank!r}: must be an integer >= 0 (0 keeps every singular value)")
        self.rank = int(rank)
        self.state_names = tuple(state_names) if state_names is not None else None
        self.input_names = tuple(input_names) if input_names is not None else None
        self._A: np.ndarray | None = None
        self._B: np.ndarray | None = None
        self._singular_values: np.ndarray | None = None
        self._rank_used = 0

    # ------------------------------------------------------------ fitting

    def fit(self, X, U, X_next=None) -> "Dmdc":
        """Discover A and B. With X_next None, X holds m snapshots and X' is X shifted by one;
        otherwise X and X_next are the explicit X and X' (n, m-1 each). Returns self."""
        X = np.asarray(X, dtype=float)
        U = np.asarray(U, dtype=float)
        if X.ndim != 2:
            raise DmdcDataError(f"X has shape {X.shape}: must be 2-D, states x snapshots")
        if U.ndim == 1:
            U = U.reshape(1, -1)
        if X_next is None:
            X, X_next = X[:, :-1], X[:, 1:]
        else:
            X_next = np.asarray(X_next, dtype=float)
            if X_next.shape != X.shape:
                raise DmdcDataError(f"X' has shape {X_next.shape} but X has {X.shape}: they must match")
        n, pairs = X.shape
        if U.ndim != 2 or U.shape[1] != pairs:
            raise DmdcDataError(
                f"U has shape {U.shape}: must be (inputs, {pairs}), one input column per snapshot pair"
            )
        n_inputs = U.shape[0]
        self._check_names(n, n_inputs)
        self._check_data(X, X_next, U)
        omega = np.vstack([X, U])
        rows = n + n_inputs
        if self.rank > rows:
            raise ValueError(
                f"rank = {self.rank}: Omega has only {rows} rows ({n} states + {n_inputs} inputs); use 0..{rows}"
            )
        numerical_rank = self._numerical_rank(omega)
        wanted = self.rank or rows
        if numerical_rank < wanted:
            raise DmdcDataError(self._rank_message(omega, n, numerical_rank, wanted))
        u_svd, s, vh = np.linalg.svd(omega, full_matrices=False)
        r = wanted
        G = X_next @ vh[:r].T @ np.diag(1.0 / s[:r]) @ u_svd[:, :r].T
        self._A, self._B = G[:, :n], G[:, n:]
        self._singular_values = s
        self._rank_used = r
        return self

    def _check_names(self, n: int, n_inputs: int) -> None:
        if self.state_names is not None and len(self.state_names) != n:
            raise ValueError(f"{len(self.state_names)} state names for {n} states")
        if self.input_names is not None and len(self.input_names) != n_inputs:
            raise ValueError(f"{len(self.input_names)} input names for {n_inputs} inputs")

    def _name(self, kind: str, i: int) -> str:
        names = self.state_names if kind == "state" else self.input_names
        return f"{kind} '{names[i]}'" if names else f"{kind} {i}"

    def _check_data(self, X: np.ndarray, X_next: np.ndarray, U: np.ndarray) -> None:
        n, pairs = X.shape
        for label, data, kind in (("X", X, "state"), ("X'", X_next, "state"), ("U", U, "input")):
            bad = np.argwhere(~np.isfinite(data))
            if bad.size:
                row, col = bad[0]
                raise DmdcDataError(
                    f"{label} holds a non-finite value ({data[row, col]}) for {self._name(kind, row)} at snapshot "
                    f"{col} ({len(bad)} non-finite in all): DMDc needs finite measurements"
                )
        unknowns = n + U.shape[0]
        if pairs < unknowns:
            raise DmdcDataError(
                f"too few snapshots: {pairs} snapshot pairs for {unknowns} unknowns per row of [A B] "
                f"({n} states + {U.shape[0]} inputs); need at least {unknowns}"
            )
        for kind, data, matrix in (("input", U, "B"), ("state", X, "A")):
            silent = [self._name(kind, i) for i in range(data.shape[0]) if not np.any(data[i])]
            if silent:
                raise DmdcDataError(
                    f"no excitation: {', '.join(silent)} is zero in every snapshot, so {matrix} cannot be identified"
                )

    @staticmethod
    def _unit_rms_svd(omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Singular values and left singular vectors of Omega with each row scaled to unit RMS."""
        scaled = omega / np.sqrt(np.mean(omega**2, axis=1, keepdims=True))
        u, s, _ = np.linalg.svd(scaled, full_matrices=False)
        return s, u

    def _numerical_rank(self, omega: np.ndarray) -> int:
        s, _ = self._unit_rms_svd(omega)
        return int(np.sum(s > RELATIVE_RANK_TOLERANCE * s[0]))

    def _rank_message(self, omega: np.ndarray, n: int, numerical_rank: int, wanted: int) -> str:
        s, u = self._unit_rms_svd(omega)
        dependent = u[:, -1]  # the combination of rows that (nearly) vanishes
        names = [self._name("state", i) for i in range(n)] + [self._name("input", i) for i in range(omega.shape[0] - n)]
        involved = [names[i] for i in np.argsort(-np.abs(dependent)) if abs(dependent[i]) > 0.1]
        return (
            f"rank-deficient data: Omega = [X; U] has numerical rank {numerical_rank} but rank {wanted} is needed "
            f"(smallest/largest singular value of its unit-RMS rows {s[-1] / s[0]:.1e}, tolerance "
            f"{RELATIVE_RANK_TOLERANCE:.0e}); nearly linearly dependent: {', '.join(involved)}. Excite the inputs "
            f"independently of each other and of the states, or set a truncation rank <= {numerical_rank}"
        )

    # ------------------------------------------------------------ results

    def _fitted(self) -> tuple[np.ndarray, np.ndarray]:
        if self._A is None or self._B is None:
            raise NotFittedError("this Dmdc has not been fitted: call fit(X, U) first")
        return self._A, self._B

    @property
    def A(self) -> np.ndarray:
        return self._fitted()[0]

    @property
    def B(self) -> np.ndarray:
        return self._fitted()[1]

    @property
    def singular_values(self) -> np.ndarray:
        self._fitted()
        return self._singular_values

    @property
    def rank_used(self) -> int:
        self._fitted()
        return self._rank_used

    def predict(self, x0, U) -> np.ndarray:
        """Free-run x[k+1] = A x[k] + B u[k] from x0 over the columns of U (any horizon, any
        inputs). Returns (n, horizon + 1), x0 first."""
        A, B = self._fitted()
        x = np.asarray(x0, dtype=float).reshape(-1)
        U = np.atleast_2d(np.asarray(U, dtype=float))
        if x.size != A.shape[0]:
            raise ValueError(f"x0 has {x.size} entries; the model has {A.shape[0]} states")
        if U.shape[0] != B.shape[1]:
            raise ValueError(f"U has {U.shape[0]} rows; the model has {B.shape[1]} inputs")
        out = np.empty((A.shape[0], U.shape[1] + 1))
        out[:, 0] = x
        for k in range(U.shape[1]):
            out[:, k + 1] = A @ out[:, k] + B @ U[:, k]
        return out

    def model(self, dt_s: float) -> LinearModel:
        """The discovered model as a discrete LinearModel with sample period dt_s."""
        A, B = self._fitted()
        if not dt_s > 0:
            raise ValueError(f"dt_s = {dt_s}: a discovered model is discrete; give its sample period (> 0)")
        return LinearModel(A.copy(), B.copy(), float(dt_s))
