//! servo_pid (being built).
