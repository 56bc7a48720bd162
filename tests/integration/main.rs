//! All integration tests in one binary (ripgrep's layout).

mod common;
mod distributed;
mod analytic;
mod cli;
mod datasets;
mod orientation;
mod transfer;
mod invariance;
mod yt_reference;
