"""The names of the DMDc sampling options, kept free of imports so the scenario parser can
validate `[dmdc]` without loading numpy-heavy modules.

What each option does is written in dmdc_node/sampling.py, dmdc_node/conditioning.py and
dmdc_node/regressors.py; why the defaults are what they are is in docs/dmdc.md.
"""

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

# Known nonlinear terms of the equations of motion (SPEC section 1), fitted as extra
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

# What the MPC feeds its prediction with (dmdc_node/estimator.py):
#   "none"    the measured states, as the thesis does;
#   "kalman"  a steady-state Kalman filter on the discovered model, process noise from the
#             identification residuals, sensor noise from the scenario's [noise] sigmas.
STATE_ESTIMATORS = ("none", "kalman")
