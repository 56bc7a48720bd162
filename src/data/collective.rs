//! Collective reads (`--io collective`) through parallel HDF5 (MPI-IO).
//!
//! Every rank knows every rank's read plan (the decomposition is computed
//! alike everywhere and [`crate::amr::FieldSource::request`] needs only the
//! hierarchy), so the schedule needs no messages:
//!
//! * files are taken in sorted order; the ranks with requests in a file
//!   form its communicator (`MPI_Comm_split` over the world, or the world
//!   itself, or `MPI_COMM_SELF` for one rank), and only they open it, with
//!   the MPI-IO driver;
//! * datasets are taken in sorted order; a rank's requests in a dataset are
//!   merged into as few hyperslab unions as keep the values in request
//!   order (a union is read in the file's C order), and each union is one
//!   collective `H5Dread` (`H5FD_MPIO_COLLECTIVE`); a rank with fewer unions
//!   than the others joins the remaining rounds with an empty selection.
//!
//! MPI-IO then aggregates the selections (two-phase I/O: a few aggregator
//! ranks read large contiguous file domains and scatter the pieces), which
//! is what parallel file systems want. Runs on the main thread, which holds
//! MPI (`Funneled`).

use crate::amr::{Cells, Request};
use crate::error::{Error, Result};
use hdf5_sys::h5d::H5Dread;
use hdf5_sys::h5p::{H5FD_mpio_xfer_t, H5Pclose, H5Pcreate, H5Pset_dxpl_mpio, H5P_CLS_DATASET_XFER};
use hdf5_sys::h5s::{H5S_seloper_t, H5Sclose, H5Screate_simple, H5Sselect_hyperslab, H5Sselect_none};
use mpi::raw::AsRaw;
use mpi::topology::{Color, SimpleCommunicator};
use mpi::traits::Communicator;
use std::collections::BTreeSet;
use std::path::PathBuf;

/// What a collective read did on this rank.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct CollectiveStats {
    /// Files this rank opened (it has requests in them).
    pub files_opened: usize,
    /// Collective `H5Dread` calls this rank joined.
    pub rounds: usize,
    /// Elements delivered to this rank.
    pub elements: u64,
    /// Over all files: the number of ranks that opened each, summed.
    pub rank_opens: usize,
    /// Files in the plan.
    pub files: usize,
}

/// MPI-IO hints for one file (HDF5 keeps its own copy).
///
/// * `romio_ds_read disable`: no data sieving. An independent strided read
///   (what ROMIO does when the ranks' requests do not interleave, and at one
///   rank) then reads the requested pieces exactly, instead of whole sieve
///   buffers spanning the gaps between them.
/// * `cb_buffer_size`: in a two-phase read an aggregator reads its file
///   domain one collective buffer at a time, gaps included, and skips the
///   buffers that no rank wants. A buffer of 1/16 of the smallest request
///   (1 KiB to 16 MiB, a power of two) bounds the gap bytes read to about
///   1/8 of the data even when requests are separated by holes (Chombo's
///   other components, FLASH's non-leaf blocks).
struct Hints(mpi::ffi::MPI_Info);

impl Hints {
    fn for_smallest_request(bytes: u64) -> Hints {
        let cb = (bytes / 16).clamp(1024, 16 << 20).next_power_of_two().min(16 << 20);
        let mut info: mpi::ffi::MPI_Info = unsafe { std::mem::zeroed() };
        unsafe {
            mpi::ffi::MPI_Info_create(&mut info);
            let set = |k: &str, v: &str| {
                let (k, v) = (std::ffi::CString::new(k).unwrap(), std::ffi::CString::new(v).unwrap());
                mpi::ffi::MPI_Info_set(info, k.as_ptr(), v.as_ptr());
            };
            set("romio_ds_read", "disable");
            set("cb_buffer_size", &cb.to_string());
        }
        Hints(info)
    }
}

impl Drop for Hints {
    fn drop(&mut self) {
        unsafe {
            mpi::ffi::MPI_Info_free(&mut self.0);
        }
    }
}

/// Can `b` follow `a` in one hyperslab union and still come after all of
/// `a`'s values in C order? True when, in some dimension d, `a` ends before
/// `b` starts and every dimension before d is the same single index in both.
fn follows(a: &Request, b: &Request) -> bool {
    for d in 0..a.start.len() {
        if a.start[d] + a.count[d] <= b.start[d] {
            return true;
        }
        if !(a.count[d] == 1 && b.count[d] == 1 && a.start[d] == b.start[d]) {
            return false;
        }
    }
    false
}

/// Group a rank's requests in one dataset (sorted by start) into unions.
fn unions(mut reqs: Vec<(usize, &Request)>) -> Vec<Vec<(usize, &Request)>> {
    reqs.sort_by(|a, b| a.1.start.cmp(&b.1.start));
    let mut out: Vec<Vec<(usize, &Request)>> = Vec::new();
    for r in reqs {
        match out.last_mut() {
            Some(g) if follows(g.last().unwrap().1, r.1) => g.push(r),
            _ => out.push(vec![r]),
        }
    }
    out
}

/// Read every request of `plans[me]` collectively with the other ranks'
/// plans (`plans[r]` for every rank of `world`, identical on all ranks).
/// Returns this rank's values, one per request of `plans[me]`, in order.
pub fn read(world: &SimpleCommunicator, plans: &[Vec<Request>]) -> Result<(Vec<Cells>, CollectiveStats)> {
    let me = world.rank() as usize;
    let p = world.size() as usize;
    if plans.len() != p {
        return Err(Error::invalid(format!("collective read plan for {} ranks in a world of {p}", plans.len())));
    }
    super::h5util::disable_file_locking();
    let files: BTreeSet<&PathBuf> = plans.iter().flatten().map(|r| &r.file).collect();
    let mut stats = CollectiveStats { files: files.len(), ..Default::default() };
    let mut out: Vec<Option<Cells>> = vec![None; plans[me].len()];
    for file in files {
        let members: Vec<usize> = (0..p).filter(|&r| plans[r].iter().any(|q| &q.file == file)).collect();
        stats.rank_opens += members.len();
        let mine = members.contains(&me);
        // The file's communicator: split only when it is neither everyone
        // nor one rank (every rank decides alike, so the split is matched).
        let sub: Option<SimpleCommunicator> = if members.len() == p {
            Some(world.duplicate())
        } else if members.len() == 1 {
            mine.then(SimpleCommunicator::self_comm)
        } else {
            world.split_by_color(if mine { Color::with_value(1) } else { Color::undefined() })
        };
        let Some(sub) = sub else { continue };
        stats.files_opened += 1;
        let smallest = members
            .iter()
            .flat_map(|&r| plans[r].iter())
            .filter(|q| &q.file == file)
            .map(|q| q.elements() * 8)
            .min()
            .unwrap_or(0);
        let info = Hints::for_smallest_request(smallest);
        let f = hdf5::File::with_options()
            // Metadata reads collective too: one rank reads each object
            // header and B-tree node and broadcasts it, instead of every rank.
            .with_fapl(|fa| fa.mpio(sub.as_raw(), Some(info.0)).all_coll_metadata_ops(true))
            .open(file)
            .map_err(|e| Error::Format { path: file.clone(), message: format!("cannot open with MPI-IO: {e}") })?;
        drop(info);
        let datasets: BTreeSet<&str> = members
            .iter()
            .flat_map(|&r| plans[r].iter())
            .filter(|q| &q.file == file)
            .map(|q| q.dataset.as_str())
            .collect();
        for dname in datasets {
            let groups_of = |r: usize| {
                let reqs: Vec<(usize, &Request)> =
                    plans[r].iter().enumerate().filter(|(_, q)| &q.file == file && q.dataset == dname).collect();
                unions(reqs)
            };
            let rounds = members.iter().map(|&r| groups_of(r).len()).max().unwrap_or(0);
            let my_groups = groups_of(me);
            let first = &my_groups.first().and_then(|g| g.first()).map(|x| x.1);
            let err = |m: String| {
                let grid = first.map(|q| format!("grid {}, ", q.grid_name)).unwrap_or_default();
                Error::Format { path: file.clone(), message: format!("{grid}dataset {dname}: {m}") }
            };
            let ds = f.dataset(dname).map_err(|e| err(format!("cannot open: {e}")))?;
            let shape: Vec<u64> = ds.shape().iter().map(|&d| d as u64).collect();
            for g in &my_groups {
                for (_, q) in g {
                    let fits = q.start.len() == shape.len()
                        && q.start.iter().zip(&q.count).zip(&shape).all(|((s, c), n)| s + c <= *n);
                    if !fits {
                        return Err(Error::Format {
                            path: file.clone(),
                            message: format!(
                                "grid {}: dataset {dname} has shape {shape:?}, too small for the hyperslab at {:?} of {:?}",
                                q.grid_name, q.start, q.count
                            ),
                        });
                    }
                }
            }
            let f32 = ds.dtype().map(|t| t.size() == 4).unwrap_or(false)
                && matches!(
                    ds.dtype().and_then(|t| t.to_descriptor()),
                    Ok(hdf5::types::TypeDescriptor::Float(hdf5::types::FloatSize::U4))
                );
            for k in 0..rounds {
                let group: &[(usize, &Request)] = my_groups.get(k).map(|g| &g[..]).unwrap_or(&[]);
                let n: u64 = group.iter().map(|(_, q)| q.elements()).sum();
                let values = read_union(&ds, &shape, group, n, f32).map_err(&err)?;
                stats.rounds += 1;
                stats.elements += n;
                // Cut the union (C order = request order) into the requests.
                let mut at = 0usize;
                for (i, q) in group {
                    let m = q.elements() as usize;
                    out[*i] = Some(match &values {
                        Cells::F32(v) => Cells::F32(v[at..at + m].to_vec()),
                        Cells::F64(v) => Cells::F64(v[at..at + m].to_vec()),
                    });
                    at += m;
                }
            }
        }
        drop(f);
    }
    let cells = out
        .into_iter()
        .enumerate()
        .map(|(i, c)| c.ok_or_else(|| Error::Message(format!("collective read left request {i} unread"))))
        .collect::<Result<Vec<_>>>()?;
    Ok((cells, stats))
}

/// One collective `H5Dread` of the union of `group`'s hyperslabs (empty
/// selection if the group is empty) into `n` values.
fn read_union(
    ds: &hdf5::Dataset,
    shape: &[u64],
    group: &[(usize, &Request)],
    n: u64,
    f32: bool,
) -> std::result::Result<Cells, String> {
    let dsid = ds.id();
    hdf5::sync::sync(|| unsafe {
        let fspace = H5Screate_simple(shape.len() as i32, shape.as_ptr(), std::ptr::null());
        let mdims = [n.max(1)];
        let mspace = H5Screate_simple(1, mdims.as_ptr(), std::ptr::null());
        let dxpl = H5Pcreate(*H5P_CLS_DATASET_XFER);
        let close = || {
            H5Sclose(fspace);
            H5Sclose(mspace);
            H5Pclose(dxpl);
        };
        if fspace < 0 || mspace < 0 || dxpl < 0 {
            close();
            return Err("cannot create the dataspaces".to_string());
        }
        let mut ok = H5Sselect_none(fspace) >= 0;
        for (_, q) in group {
            ok &= H5Sselect_hyperslab(
                fspace,
                H5S_seloper_t::H5S_SELECT_OR,
                q.start.as_ptr(),
                std::ptr::null(),
                q.count.as_ptr(),
                std::ptr::null(),
            ) >= 0;
        }
        if n == 0 {
            ok &= H5Sselect_none(mspace) >= 0;
        }
        ok &= H5Pset_dxpl_mpio(dxpl, H5FD_mpio_xfer_t::H5FD_MPIO_COLLECTIVE) >= 0;
        if !ok {
            close();
            return Err("cannot select the hyperslabs".to_string());
        }
        let mut v32 = Vec::new();
        let mut v64 = Vec::new();
        let (memtype, buf) = if f32 {
            v32 = vec![0f32; n.max(1) as usize];
            (*hdf5_sys::h5t::H5T_NATIVE_FLOAT, v32.as_mut_ptr() as *mut std::ffi::c_void)
        } else {
            v64 = vec![0f64; n.max(1) as usize];
            (*hdf5_sys::h5t::H5T_NATIVE_DOUBLE, v64.as_mut_ptr() as *mut std::ffi::c_void)
        };
        let rc = H5Dread(dsid, memtype, mspace, fspace, dxpl, buf);
        close();
        if rc < 0 {
            return Err("collective read failed".to_string());
        }
        v32.truncate(n as usize);
        v64.truncate(n as usize);
        Ok(if f32 { Cells::F32(v32) } else { Cells::F64(v64) })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::amr::IBox;

    fn req(start: &[u64], count: &[u64]) -> Request {
        Request {
            file: "f".into(),
            dataset: "d".into(),
            start: start.to_vec(),
            count: count.to_vec(),
            grid: 0,
            box_: IBox::new([0; 3], [1; 3]),
            grid_name: "g".into(),
        }
    }

    #[test]
    fn unions_keep_request_order_in_c_order() {
        // Athena-like: same variable, different blocks: one union.
        let a = req(&[0, 3, 0, 0, 0], &[1, 1, 4, 4, 4]);
        let b = req(&[0, 1, 0, 0, 0], &[1, 1, 4, 4, 4]);
        assert!(follows(&b, &a) && !follows(&a, &b));
        let g = unions(vec![(0, &a), (1, &b)]);
        assert_eq!(g.len(), 1);
        assert_eq!(g[0].iter().map(|x| x.0).collect::<Vec<_>>(), vec![1, 0]);
        // z-slabs of one 3D box: one union; boxes side by side in x: two.
        let z0 = req(&[0, 0, 0], &[4, 8, 8]);
        let z1 = req(&[4, 0, 0], &[4, 8, 8]);
        assert_eq!(unions(vec![(0, &z0), (1, &z1)]).len(), 1);
        let x0 = req(&[0, 0, 0], &[8, 8, 4]);
        let x1 = req(&[0, 0, 4], &[8, 8, 4]);
        assert!(!follows(&x0, &x1));
        assert_eq!(unions(vec![(0, &x0), (1, &x1)]).len(), 2);
        // Two variables of one block with full ranges after: the variable
        // index is the leading single index, so var 0 precedes var 1.
        let v0 = req(&[0, 2, 0, 0, 0], &[1, 1, 4, 4, 4]);
        let v1 = req(&[1, 2, 0, 0, 0], &[1, 1, 4, 4, 4]);
        assert!(follows(&v0, &v1));
    }
}
