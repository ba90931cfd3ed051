//! Fitting, meshing, metrics (filled by the inference issue).
