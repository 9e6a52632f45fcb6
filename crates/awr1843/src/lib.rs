//! awr1843 (being built).
