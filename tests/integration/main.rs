//! All integration tests in one binary (ripgrep's layout).

mod analytic;
mod annotations;
mod bad_files;
mod bad_input;
mod bricks;
mod cli;
mod common;
mod datasets;
mod distributed;
mod faults;
mod fuzz;
mod invariance;
mod kernel_work;
mod lenses;
mod measures;
mod movies;
mod orientation;
mod projection_walk;
mod render_packets;
mod scaling;
mod scenes;
mod soak;
mod toolbox;
mod transfer;
mod yt_reference;
