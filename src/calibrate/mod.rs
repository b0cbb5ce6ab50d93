//! Calibration: fit model parameters to measured chamber pressure (issue 5).
