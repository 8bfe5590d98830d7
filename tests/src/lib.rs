//! End-to-end tests of the whole stack live in `tests/tests/`; this crate has no library code.
