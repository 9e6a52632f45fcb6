//! ekf (being built).
