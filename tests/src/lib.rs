//! End-to-end tests of Saner live in `tests/`; this crate has no library code of its own.
