//! brickcast: an MPI-first volume renderer for adaptive-mesh-refinement data.
//!
//! Pipeline (see [`pipeline`]): a frontend ([`data`]) opens an AMR hierarchy
//! ([`amr`]); the kd-tree ([`kdtree`]) partitions it into bricks of the finest
//! data, which [`volume`] fills with vertex-centred values; a lens
//! ([`camera`]) casts rays that [`raycast`] integrates through a transfer
//! function ([`transfer`]) into partial images ([`image`]), which
//! [`composite`] blends across ranks over [`comm`]; [`output`] writes them and
//! [`telemetry`] times each phase.

pub mod amr;
pub mod annotate;
pub mod budget;
pub mod camera;
pub mod cli;
pub mod comm;
pub mod composite;
pub mod data;
pub mod decompose;
pub mod error;
pub mod fault;
pub mod image;
pub mod kdtree;
pub mod motion;
pub mod output;
pub mod overlay;
pub mod pipeline;
pub mod progress;
pub mod raycast;
pub mod scaling;
pub mod scene;
pub mod telemetry;
pub mod tfhelper;
pub mod transfer;
pub mod volume;

pub use error::{Error, Result};
