"""The DMDc's [dmdc] table: its options, what each name means, and its parser.

What each option does is written in dmdc_node/sampling.py, dmdc_node/conditioning.py and
dmdc_node/regressors.py; why the defaults are what they are is in docs/dmdc.md.
"""

from __future__ import annotations

from dataclasses import dataclass


# How u_k is taken from the 1 kHz measured deflections of the interval [t_k, t_k+1]:
#   "instant"         u(t_k), the thesis's DMDc;
#   "mean"            the interval mean, the constant input with the same effect to first order;
#   "mean_and_slope"  the mean, plus the interval's first Legendre moment as an extra
#                     regressor that is fitted and then dropped from the published B.
INPUT_SAMPLINGS = ("instant", "mean", "mean_and_slope")

# How the measured channels are made consistent in time before sampling:
#   "none"            as measured;
#   "group_delay"     each channel delayed so that all lag the aircraft by the largest
#                     sensor group delay (the deflections, measured directly, included);
#   "sensor_matched"  each channel filtered by the sensor models of the other channels, so
#                     every channel has passed through the same dynamics.
SENSOR_ALIGNMENTS = ("none", "group_delay", "sensor_matched")

# Known nonlinear terms of the equations of motion (docs/model.md, section 1), fitted as extra
# regressors and dropped from the published model, so that A and B are the trim
# linearisation rather than an amplitude-dependent secant of it.
NUISANCE_TERMS = ("beta2", "beta3", "sin_phi", "r_cos_phi")

# How G = [A B] is solved for from the snapshot rows (dmdc_node/instrumental.py):
#   "least_squares"           the thesis's DMDc, G = X' Omega^+ (eq 2.11);
#   "instrumental_variables"  G = X' Z^T (Omega Z^T)^-1 with the instruments Z the
#                             regressors two samples earlier (the noise-free inputs their
#                             own instruments while the loop is open): measurement noise in
#                             the regressors no longer biases A.
REGRESSIONS = ("least_squares", "instrumental_variables")



@dataclass(frozen=True)
class DmdcConfig:
    """How the DMDc samples the 1 kHz measurements (docs/dmdc.md explains each choice)."""

    rank: int  # 0: no truncation
    input_sampling: str = "mean_and_slope"  # "instant" + "none" + no terms: the thesis's plain DMDc
    sensor_alignment: str = "sensor_matched"
    nuisance_terms: tuple[str, ...] = NUISANCE_TERMS
    regression: str = "least_squares"  # or "instrumental_variables" (noise-robust)
    adaptive: bool = False  # keep updating the model online (dmdc_node/adaptive.py)
    forgetting: float = 0.996  # per snapshot; memory 1 / (1 - forgetting) snapshots
    update_every_s: float = 1.0  # how often an adaptive model is published


def parse_dmdc(dm, period_ticks: int, rate_hz: int) -> DmdcConfig:
    """The [dmdc] table through a TableReader, for a DMDc stepping every `period_ticks` ticks."""
    terms = dm.raw("nuisance_terms")
    if not (isinstance(terms, list) and all(t in NUISANCE_TERMS for t in terms) and len(set(terms)) == len(terms)):
        names = ", ".join(f'"{t}"' for t in NUISANCE_TERMS)
        dm.fail("nuisance_terms", terms, f"must be a list of distinct names from {names} ([] for none)")
    adaptive = dm.boolean("adaptive")
    forgetting = dm.number("forgetting", positive=True)
    if forgetting > 1:
        dm.fail("forgetting", forgetting, "must be in (0, 1]: the weight an old snapshot keeps per new one (1: no forgetting)")
    update_every_s = dm.number("update_every_s", positive=True)
    if abs(update_every_s * rate_hz - round(update_every_s * rate_hz)) > 1e-9:
        dm.fail("update_every_s", update_every_s, f"must be a whole number of DMDc periods (1/rate_hz = {1 / rate_hz} s)")
    config = DmdcConfig(
        int(dm.number("rank", integer=True, min_value=0)),
        dm.choice("input_sampling", INPUT_SAMPLINGS),
        dm.choice("sensor_alignment", SENSOR_ALIGNMENTS),
        tuple(terms),
        dm.choice("regression", REGRESSIONS),
        adaptive,
        float(forgetting),
        float(update_every_s),
    )
    dm.done()
    width = 6 + (2 if config.input_sampling == "mean_and_slope" else 0) + len(config.nuisance_terms)
    if config.rank > width:
        dm.fail("rank", config.rank, f"must be 0..{width}: Omega has {width} rows with these options (4 states, 2 "
                f"inputs and {width - 6} extra regressors)")  # fmt: skip
    return config


def rate_text(tick_s: float) -> str:
    """The measurement rows' rate as a person writes it: "1 kHz", "2.5 kHz", "500 Hz"."""
    hz = 1.0 / tick_s
    return f"{hz / 1000:g} kHz" if hz >= 1000 else f"{hz:g} Hz"

