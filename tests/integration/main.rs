//! All integration tests in one binary (ripgrep's layout).

mod common;
mod analytic;
mod invariance;
mod yt_reference;
