//! `brickcast info`: a dataset's metadata (domain, levels, grids, cells,
//! fields) and, unless skipped, each field's extrema over the finest data.

use crate::error::Result;
use crate::fault;

/// The `info` report.
pub fn info(spec: &str, format: Option<crate::data::Format>, extrema: bool) -> Result<String> {
    fault::enter("open", 0)?;
    let ds = match format {
        Some(f) => crate::data::open_as(spec, f)?,
        None => crate::data::open(spec)?,
    };
    let h = &ds.hierarchy;
    let mut s = String::new();
    s.push_str(&format!("dataset: {}\n", h.name));
    s.push_str(&format!("domain: {:?} .. {:?}\n", h.domain_left.to_array(), h.domain_right.to_array()));
    s.push_str(&format!("root cells: {:?}\n", h.root_dims));
    s.push_str(&format!("levels: {}\n", h.num_levels()));
    let per = h.grids_per_level();
    for (l, n) in per.iter().enumerate() {
        let cells: u64 = h.grids.iter().filter(|g| g.level as usize == l).map(|g| g.num_cells()).sum();
        let ratio = if l + 1 < per.len() { format!(", refine by {}", h.ratio(l as u32)) } else { String::new() };
        s.push_str(&format!(
            "  level {l}: {n} grids, {cells} cells, cell width {:?}{ratio}\n",
            h.cell_width(l as u32).to_array()
        ));
    }
    s.push_str(&format!("total cells: {}\n", h.grids.iter().map(|g| g.num_cells()).sum::<u64>()));
    s.push_str(&format!("fields: {}\n", h.fields.join(", ")));
    for (k, v) in &h.notes {
        s.push_str(&format!("{k}: {v}\n"));
    }
    if extrema {
        // The extrema read one grid at a time: the largest must fit.
        let largest = h.grids.iter().map(|g| g.num_cells()).max().unwrap_or(0);
        let volume = largest.saturating_mul(crate::budget::VOLUME_BYTES_PER_CELL);
        crate::budget::check("the extrema (use --no-extrema to skip them)", volume, &|_| 0, 1)?;
        for f in &h.fields {
            let (lo, hi, _) = ds.field_extrema(f)?;
            s.push_str(&format!("extrema of {f} (finest data): min {lo:.6e}, max {hi:.6e}\n"));
        }
    }
    Ok(s)
}
