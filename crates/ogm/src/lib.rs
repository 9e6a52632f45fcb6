//! ogm (being built).
