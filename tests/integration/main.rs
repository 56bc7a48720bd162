//! All integration tests in one binary (ripgrep's layout).

mod common;
mod yt_reference;
