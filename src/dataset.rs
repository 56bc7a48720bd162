//! Opening a dataset: the frontend is detected from the path (or forced),
//! and the result gives the hierarchy's metadata and fields at once and a
//! field's extrema on demand ([`Dataset::field_extrema`]). Field data is
//! read only by a [`crate::scene::Scene`] (each rank its own subtree).

pub use crate::amr::Dataset;

impl Dataset {
    /// Open `spec` (a file or directory of one of the supported formats, a
    /// `FILE:FIELD` spec, or `demo`), detecting its format.
    pub fn open(spec: &str) -> crate::Result<Dataset> {
        crate::data::open(spec)
    }

    /// Open `spec` as `format`.
    pub fn open_as(spec: &str, format: crate::data::Format) -> crate::Result<Dataset> {
        crate::data::open_as(spec, format)
    }

    /// The fields the dataset holds.
    pub fn fields(&self) -> &[String] {
        &self.hierarchy.fields
    }
}
