//! The read stage of a scene: the decomposition within this rank's memory
//! budget, and a field's cells for this rank's bricks, read independently
//! or collectively (MPI-IO).

use crate::amr::Dataset;
use crate::comm::Comm;
use crate::decompose::Decomposition;
use crate::error::{Error, Result};
use crate::kdtree::KdTree;
use crate::settings::IoMode;

/// Refuse `--io collective` where it cannot work, before anything is read:
/// outside the MPI world, or for a dataset whose `field` is not read through
/// HDF5 hyperslabs. `dataset` names it in the message as the caller knows it
/// (the CLI: as given on the command line). The one check: the commands run
/// it before the outputs are validated, [`Scene::prepare`](super::Scene::prepare)
/// before it decomposes.
pub(crate) fn check_io(ds: &Dataset, comm: &dyn Comm, io: IoMode, field: &str, dataset: &str) -> Result<()> {
    if io == IoMode::Collective {
        if comm.mpi().is_none() {
            return Err(needs_the_world());
        }
        let g = &ds.hierarchy.grids[0];
        if ds.source.request(g, field, &g.cells).is_none() {
            return Err(Error::invalid(format!(
                "--io collective: dataset '{dataset}' is not read through HDF5 hyperslabs; use --io independent"
            )));
        }
    }
    Ok(())
}

/// `--io collective` without the MPI world (one process started without a
/// launcher, or a movie's frame group).
fn needs_the_world() -> Error {
    Error::invalid(
        "--io collective needs the MPI world: start under mpirun or srun (one rank is fine), without --frame-groups",
    )
}

/// The cell cache of `field` for this rank's `tree`. Under `--io
/// collective` its prefetched boxes are read first, collectively: every
/// rank plans every rank's reads from the decomposition (no messages), and
/// [`crate::data::collective::read`] reads them file by file with the ranks
/// that share each file.
pub(super) fn field_cache<'a>(
    comm: &dyn Comm,
    ds: &'a Dataset,
    io: IoMode,
    brick_size: i64,
    dec: &Decomposition,
    field: &str,
    tree: &KdTree,
) -> Result<crate::volume::CellCache<'a>> {
    use crate::volume::CellCache;
    let cache = CellCache::for_tree(ds, field, tree);
    if io != IoMode::Collective {
        return Ok(cache);
    }
    let world = comm.mpi().ok_or_else(needs_the_world)?;
    let me = comm.rank();
    let h = &ds.hierarchy;
    let mut plans = Vec::with_capacity(comm.size());
    for r in 0..comm.size() {
        let reads = if r == me {
            cache.planned_reads()
        } else {
            CellCache::for_tree(ds, field, &KdTree::build(h, dec.boxes[r], brick_size)).planned_reads()
        };
        let mut reqs: Vec<crate::amr::Request> = Vec::with_capacity(reads.len());
        for (g, b) in reads {
            let q = ds.source.request(&h.grids[g], field, &b).ok_or_else(|| {
                Error::invalid(format!(
                    "--io collective: dataset '{}' is not read through HDF5 hyperslabs; use --io independent",
                    h.name
                ))
            })?;
            // One request per hyperslab (a Chombo box component serves every piece).
            if !reqs
                .iter()
                .any(|o| o.file == q.file && o.dataset == q.dataset && o.start == q.start && o.count == q.count)
            {
                reqs.push(q);
            }
        }
        plans.push(reqs);
    }
    let (values, st) = crate::data::collective::read(world, &plans)?;
    for (q, v) in plans[me].iter().zip(values) {
        ds.source.deliver(&h.grids[q.grid], field, q, v);
    }
    tracing::debug!("rank {me}: collective read of '{field}': {st:?}");
    if me == 0 {
        tracing::info!(
            "collective read of '{field}': {} file(s), opened {} time(s) over {} rank(s); rank 0 joined {} collective read(s)",
            st.files,
            st.rank_opens,
            comm.size(),
            st.rounds
        );
    }
    Ok(cache)
}

/// The decomposition over the ranks of `comm` (logged on rank 0).
fn decompose(ds: &Dataset, comm: &dyn Comm) -> Decomposition {
    let dec = Decomposition::new(&ds.hierarchy, comm.size());
    if comm.rank() == 0 && comm.size() > 1 {
        tracing::info!(
            "decomposition: {} ranks, estimated cost imbalance (max/mean) {:.3}",
            comm.size(),
            dec.imbalance()
        );
    }
    dec
}

/// Check this rank's memory (`bytes_per_cell` of its cells, `image(p)` at p
/// ranks), then decompose: an even share first (the decomposition itself
/// costs memory in proportion to the data), then the rank's actual region.
pub(super) fn decompose_within_budget(
    ds: &Dataset,
    comm: &dyn Comm,
    what: &str,
    bytes_per_cell: u64,
    image: &dyn Fn(usize) -> u64,
) -> Result<Decomposition> {
    let h = &ds.hierarchy;
    let check = |cells: u64| crate::budget::check(what, cells.saturating_mul(bytes_per_cell), image, comm.size());
    check(h.total_cells() / comm.size() as u64)?;
    let dec = decompose(ds, comm);
    check(crate::budget::cells_in_region(h, &dec.boxes[comm.rank()]))?;
    Ok(dec)
}
