//! bno055 (being built).
