//! brickcast: an MPI-first volume renderer for adaptive-mesh-refinement data.
//!
//! The library in one page (see `docs/library.md`):
//!
//! - [`Dataset::open`] opens an AMR hierarchy ([`amr`], through a
//!   frontend of [`data`]): metadata and fields at once, extrema on demand.
//! - [`scene::Scene::prepare`] decomposes it over the ranks of a [`comm::Comm`]
//!   ([`decompose`]), and each rank reads only its own subtree into kd-tree
//!   bricks ([`kdtree`], [`volume`]), once.
//! - [`scene::Scene::render`] and [`scene::Scene::project`] make a
//!   [`frame::Frame`] for any camera ([`camera`]) and transfer function
//!   ([`transfer::TransferFunction`]) with no read and no rebuild: rays
//!   sampled by [`raycast`], partial images composited over the ranks by
//!   [`composite`], through one frame executor ([`frame`]).
//! - [`output`] writes frames; [`commands`] are the CLI's five commands, each
//!   a thin client of the above, driven by validated [`settings`].

// `!(a > b)` is not `a <= b` when either is NaN: the numeric checks here
// are written negated on purpose, so that a NaN fails them. Clippy's
// `neg_cmp_op_on_partial_ord` would have them rewritten into comparisons
// that let NaN through; it is allowed once, for the whole crate.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod amr;
pub mod annotate;
pub mod budget;
pub mod camera;
pub mod cli;
pub mod comm;
pub mod commands;
pub mod composite;
pub mod data;
pub mod dataset;
pub mod decompose;
pub mod error;
pub mod fault;
pub mod frame;
pub mod image;
pub mod interrupt;
pub mod kdtree;
pub mod motion;
pub mod output;
pub mod overlay;
pub mod progress;
pub mod raycast;
pub mod scaling;
pub mod scene;
pub mod settings;
pub mod telemetry;
pub mod tfhelper;
pub mod transfer;
pub mod volume;

pub use amr::Dataset;
pub use error::{Error, Result};
pub use scene::Scene;
