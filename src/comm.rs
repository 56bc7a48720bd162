//! Communication behind a small trait: the only module that imports `mpi`.
//!
//! Backends:
//! * [`SingleComm`]: one process, no MPI;
//! * [`LocalComm`]: P fake ranks as threads of one process, over channels, so
//!   compositing and decomposition are tested without MPI;
//! * [`MpiComm`]: rsmpi, initialised with `Threading::Funneled`: every MPI call
//!   stays on the main thread while rayon threads render.
//!
//! Messages are byte vectors tagged by the caller; collectives have default
//! implementations over point-to-point messages that backends may override.

use crate::error::{Error, Result};
use mpi::datatype::Equivalence;
use std::collections::HashMap;
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::Mutex;

/// Reduction operators.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReduceOp {
    Min,
    Max,
    Sum,
}

impl ReduceOp {
    fn apply(self, a: f64, b: f64) -> f64 {
        match self {
            ReduceOp::Min => a.min(b),
            ReduceOp::Max => a.max(b),
            ReduceOp::Sum => a + b,
        }
    }
}

const TAG_REDUCE: u32 = 0x7000_0001;
const TAG_BCAST: u32 = 0x7000_0002;
const TAG_GATHER: u32 = 0x7000_0003;

/// What the pipeline needs from the transport.
pub trait Comm {
    fn rank(&self) -> usize;
    fn size(&self) -> usize;
    /// Send bytes to `to` (may buffer; never waits for the matching receive
    /// in the in-process backend).
    fn send(&self, to: usize, tag: u32, data: &[u8]) -> Result<()>;
    /// Receive the next message with `tag` from `from`.
    fn recv(&self, from: usize, tag: u32) -> Result<Vec<u8>>;
    /// Exchange with a peer without deadlock.
    fn sendrecv(&self, peer: usize, tag: u32, data: &[u8]) -> Result<Vec<u8>> {
        if peer == self.rank() {
            return Ok(data.to_vec());
        }
        self.send(peer, tag, data)?;
        self.recv(peer, tag)
    }
    /// Send to `to` and receive from `from` at once (a ring step), without deadlock.
    fn sendrecv_pair(&self, to: usize, from: usize, tag: u32, data: &[u8]) -> Result<Vec<u8>> {
        if to == from {
            return self.sendrecv(to, tag, data);
        }
        self.send(to, tag, data)?;
        self.recv(from, tag)
    }
    /// [`Comm::sendrecv_pair`] into a buffer whose size the caller knows
    /// (it must equal the incoming message's): MPI receives in place, with
    /// no allocation or copy.
    fn sendrecv_into(&self, to: usize, from: usize, tag: u32, data: &[u8], into: &mut [u8]) -> Result<()> {
        let got = self.sendrecv_pair(to, from, tag, data)?;
        if got.len() != into.len() {
            return Err(crate::error::Error::invalid(format!(
                "message from rank {from}: {} bytes where {} were expected",
                got.len(),
                into.len()
            )));
        }
        into.copy_from_slice(&got);
        Ok(())
    }
    /// [`Comm::sendrecv_pair`] into a buffer that holds at least the
    /// incoming message, whose size the caller knows only a bound of;
    /// returns its length. MPI probes for the length and receives in place.
    fn sendrecv_upto(&self, to: usize, from: usize, tag: u32, data: &[u8], into: &mut [u8]) -> Result<usize> {
        let got = self.sendrecv_pair(to, from, tag, data)?;
        if got.len() > into.len() {
            return Err(too_long(from, got.len(), into.len()));
        }
        into[..got.len()].copy_from_slice(&got);
        Ok(got.len())
    }
    /// Element-wise reduction of `vals` over all ranks, result on every rank.
    fn allreduce(&self, vals: &mut [f64], op: ReduceOp) -> Result<()> {
        let n = self.size();
        if n == 1 {
            return Ok(());
        }
        if self.rank() == 0 {
            for r in 1..n {
                let v: Vec<f64> = bytemuck::pod_collect_to_vec(&self.recv(r, TAG_REDUCE)?);
                for (a, b) in vals.iter_mut().zip(v) {
                    *a = op.apply(*a, b);
                }
            }
            for r in 1..n {
                self.send(r, TAG_BCAST, bytemuck::cast_slice(vals))?;
            }
        } else {
            self.send(0, TAG_REDUCE, bytemuck::cast_slice(vals))?;
            let v: Vec<f64> = bytemuck::pod_collect_to_vec(&self.recv(0, TAG_BCAST)?);
            vals.copy_from_slice(&v);
        }
        Ok(())
    }
    /// Gather one byte vector per rank on rank 0 (`None` elsewhere).
    fn gather(&self, data: &[u8]) -> Result<Option<Vec<Vec<u8>>>> {
        if self.rank() == 0 {
            let mut out = vec![data.to_vec()];
            for r in 1..self.size() {
                out.push(self.recv(r, TAG_GATHER)?);
            }
            Ok(Some(out))
        } else {
            self.send(0, TAG_GATHER, data)?;
            Ok(None)
        }
    }
    fn barrier(&self) -> Result<()> {
        let mut v = [0.0];
        self.allreduce(&mut v, ReduceOp::Sum)
    }
    /// Stop every rank with `code` (MPI_Abort under MPI).
    fn abort(&self, code: i32) -> ! {
        std::process::exit(code)
    }
    /// A description of the transport for the run log.
    fn describe(&self) -> String;
    /// The MPI communicator behind this one, when it is a whole MPI world
    /// (collective file reads need it); `None` for in-process backends and
    /// sub-groups.
    fn mpi(&self) -> Option<&mpi::topology::SimpleCommunicator> {
        None
    }
}

/// One process, no communication.
pub struct SingleComm;

impl Comm for SingleComm {
    fn rank(&self) -> usize {
        0
    }
    fn size(&self) -> usize {
        1
    }
    fn send(&self, _to: usize, _tag: u32, _data: &[u8]) -> Result<()> {
        Err(Error::Comm("send on a single-process communicator".into()))
    }
    fn recv(&self, _from: usize, _tag: u32) -> Result<Vec<u8>> {
        Err(Error::Comm("recv on a single-process communicator".into()))
    }
    fn describe(&self) -> String {
        "single process (no MPI)".into()
    }
}

type Msg = (usize, u32, Vec<u8>);

/// Messages received while waiting for another, by (source rank, tag), oldest first.
type Pending = HashMap<(usize, u32), Vec<Vec<u8>>>;

/// A fake rank of an in-process group (threads and channels).
pub struct LocalComm {
    rank: usize,
    size: usize,
    senders: Vec<Sender<Msg>>,
    inbox: Mutex<(Receiver<Msg>, Pending)>,
}

impl LocalComm {
    /// Run `f` on `size` fake ranks (threads); results in rank order.
    pub fn run<T: Send>(size: usize, f: impl Fn(&LocalComm) -> T + Sync) -> Vec<T> {
        let (senders, receivers): (Vec<_>, Vec<_>) = (0..size).map(|_| channel::<Msg>()).unzip();
        let comms: Vec<LocalComm> = receivers
            .into_iter()
            .enumerate()
            .map(|(rank, rx)| LocalComm {
                rank,
                size,
                senders: senders.clone(),
                inbox: Mutex::new((rx, HashMap::new())),
            })
            .collect();
        std::thread::scope(|s| {
            let handles: Vec<_> = comms.iter().map(|c| s.spawn(|| f(c))).collect();
            handles.into_iter().map(|h| h.join().expect("fake rank panicked")).collect()
        })
    }
}

impl Comm for LocalComm {
    fn rank(&self) -> usize {
        self.rank
    }
    fn size(&self) -> usize {
        self.size
    }
    fn send(&self, to: usize, tag: u32, data: &[u8]) -> Result<()> {
        self.senders[to].send((self.rank, tag, data.to_vec())).map_err(|_| Error::Comm(format!("rank {to} is gone")))
    }
    fn recv(&self, from: usize, tag: u32) -> Result<Vec<u8>> {
        let mut g = self.inbox.lock().unwrap();
        let (rx, pending) = &mut *g;
        if let Some(q) = pending.get_mut(&(from, tag)) {
            if !q.is_empty() {
                return Ok(q.remove(0));
            }
        }
        loop {
            let (src, t, data) = rx
                .recv_timeout(std::time::Duration::from_secs(120))
                .map_err(|_| Error::Comm(format!("rank {}: no message from rank {from} (tag {tag})", self.rank)))?;
            if src == from && t == tag {
                return Ok(data);
            }
            pending.entry((src, t)).or_default().push(data);
        }
    }
    fn describe(&self) -> String {
        format!("in-process group of {} fake ranks", self.size)
    }
}

/// MPI through rsmpi. Create once, on the main thread.
pub struct MpiComm {
    /// `None`: MPI was initialised by another library (mpi4py), which
    /// finalises it.
    _universe: Option<mpi::environment::Universe>,
    world: mpi::topology::SimpleCommunicator,
    threading: mpi::Threading,
}

impl MpiComm {
    /// Initialise MPI with `Funneled` threading (rayon threads never call MPI).
    pub fn init() -> Result<MpiComm> {
        let (universe, threading) = mpi::initialize_with_threading(mpi::Threading::Funneled)
            .ok_or_else(|| Error::Comm("MPI was already initialised".into()))?;
        if threading < mpi::Threading::Funneled {
            return Err(Error::Comm(format!("MPI granted thread level {threading:?}, brickcast needs Funneled")));
        }
        let world = universe.world();
        Ok(MpiComm { _universe: Some(universe), world, threading })
    }

    /// Use an MPI that another library (mpi4py) initialised: its world,
    /// which it keeps and finalises.
    pub fn adopt() -> Result<MpiComm> {
        if !Self::is_initialized() {
            return Err(Error::Comm("MPI is not initialised: nothing to adopt".into()));
        }
        let threading = mpi::environment::threading_support();
        if threading < mpi::Threading::Funneled {
            return Err(Error::Comm(format!(
                "MPI was initialised with thread level {threading:?}; brickcast needs Funneled or above \
                 (mpi4py's default is Multiple)"
            )));
        }
        Ok(MpiComm { _universe: None, world: mpi::topology::SimpleCommunicator::world(), threading })
    }

    /// Whether MPI is initialised (and not finalised) in this process.
    pub fn is_initialized() -> bool {
        mpi::environment::is_initialized() && !mpi::environment::is_finalized()
    }

    /// Finalise MPI now, for a communicator that is never dropped (the
    /// Python module's, at interpreter exit). Nothing may use MPI after.
    pub fn finalize() {
        if Self::is_initialized() {
            // SAFETY: MPI is initialised and not finalised; the caller
            // promises no MPI call follows.
            unsafe {
                mpi::ffi::MPI_Finalize();
            }
        }
    }

    /// Is this process started by an MPI launcher (mpirun, mpiexec, srun)?
    pub fn launched_by_mpi() -> bool {
        let has = |k: &str| std::env::var_os(k).is_some();
        if let Ok(v) = std::env::var("BRICKCAST_MPI") {
            return v != "0";
        }
        has("OMPI_COMM_WORLD_SIZE") || has("PMI_SIZE") || has("PMI_RANK") || has("PMIX_RANK") || has("MPI_LOCALNRANKS")
    }
}

impl Comm for MpiComm {
    fn rank(&self) -> usize {
        use mpi::traits::Communicator;
        self.world.rank() as usize
    }
    fn size(&self) -> usize {
        use mpi::traits::Communicator;
        self.world.size() as usize
    }
    fn send(&self, to: usize, tag: u32, data: &[u8]) -> Result<()> {
        use mpi::traits::{Communicator, Destination};
        self.world.process_at_rank(to as i32).send_with_tag(data, tag as i32);
        Ok(())
    }
    fn recv(&self, from: usize, tag: u32) -> Result<Vec<u8>> {
        use mpi::traits::{Communicator, Source};
        let p = self.world.process_at_rank(from as i32);
        wait_for_message(&p, tag);
        let (v, _) = p.receive_vec_with_tag::<u8>(tag as i32);
        Ok(v)
    }
    fn sendrecv(&self, peer: usize, tag: u32, data: &[u8]) -> Result<Vec<u8>> {
        if peer == self.rank() {
            return Ok(data.to_vec());
        }
        self.sendrecv_pair(peer, peer, tag, data)
    }
    fn sendrecv_pair(&self, to: usize, from: usize, tag: u32, data: &[u8]) -> Result<Vec<u8>> {
        use mpi::traits::{Communicator, Destination, Source};
        let out = mpi::request::scope(|scope| {
            let req = self.world.process_at_rank(to as i32).immediate_send_with_tag(scope, data, tag as i32);
            let p = self.world.process_at_rank(from as i32);
            wait_for_message(&p, tag);
            let (v, _) = p.receive_vec_with_tag::<u8>(tag as i32);
            req.wait();
            v
        });
        Ok(out)
    }
    fn sendrecv_into(&self, to: usize, from: usize, tag: u32, data: &[u8], into: &mut [u8]) -> Result<()> {
        use mpi::traits::{Communicator, Destination, Source};
        let expected = into.len();
        let st = mpi::request::scope(|scope| {
            let s = self.world.process_at_rank(to as i32).immediate_send_with_tag(scope, data, tag as i32);
            let r = self.world.process_at_rank(from as i32).immediate_receive_into_with_tag(scope, into, tag as i32);
            // The peer is here (the header came first): the bytes flow at
            // once, and blocking waits keep the transport progressing.
            let st = r.wait();
            s.wait();
            st
        });
        let n = st.count(u8::equivalent_datatype()) as usize;
        if n != expected {
            return Err(crate::error::Error::invalid(format!(
                "message from rank {from}: {n} bytes where {expected} were expected"
            )));
        }
        Ok(())
    }
    fn sendrecv_upto(&self, to: usize, from: usize, tag: u32, data: &[u8], into: &mut [u8]) -> Result<usize> {
        use mpi::traits::{Communicator, Destination, Source};
        // Received into the whole buffer: MPI takes a shorter message and
        // says its length; a longer one is a truncation error, which MPI's
        // default handler makes fatal to the job (no rank is left waiting
        // on a message nobody receives).
        let st = mpi::request::scope(|scope| {
            let s = self.world.process_at_rank(to as i32).immediate_send_with_tag(scope, data, tag as i32);
            let r = self.world.process_at_rank(from as i32).immediate_receive_into_with_tag(scope, into, tag as i32);
            // As in `sendrecv_into`: the peer is here (a header came first).
            let st = r.wait();
            s.wait();
            st
        });
        Ok(st.count(u8::equivalent_datatype()) as usize)
    }
    fn allreduce(&self, vals: &mut [f64], op: ReduceOp) -> Result<()> {
        use mpi::collective::SystemOperation;
        use mpi::traits::CommunicatorCollectives;
        let local = vals.to_vec();
        match op {
            ReduceOp::Min => self.world.all_reduce_into(&local[..], vals, SystemOperation::min()),
            ReduceOp::Max => self.world.all_reduce_into(&local[..], vals, SystemOperation::max()),
            ReduceOp::Sum => self.world.all_reduce_into(&local[..], vals, SystemOperation::sum()),
        }
        Ok(())
    }
    fn barrier(&self) -> Result<()> {
        use mpi::traits::CommunicatorCollectives;
        self.world.barrier();
        Ok(())
    }
    fn abort(&self, code: i32) -> ! {
        use mpi::traits::Communicator;
        self.world.abort(code)
    }
    fn mpi(&self) -> Option<&mpi::topology::SimpleCommunicator> {
        Some(&self.world)
    }
    fn describe(&self) -> String {
        let lib = mpi::environment::library_version().unwrap_or_default();
        let lib = lib.replace('\0', "");
        let lib = lib.lines().next().unwrap_or("").trim().trim_end_matches(',').to_string();
        let (maj, min) = mpi::environment::version();
        format!("MPI {maj}.{min}, {lib}, thread level {:?}", self.threading)
    }
}

/// Wait until a message with `tag` from `p` has arrived, testing and
/// sleeping between tests: a blocking MPI call spins on its core, which
/// would take the core from this rank's own render threads (tiles are
/// rendered while earlier ones composite). Only the wait for a message's
/// arrival sleeps; moving the bytes then uses blocking calls, which keep the
/// transport progressing at full speed.
fn wait_for_message(p: &mpi::topology::Process<'_>, tag: u32) -> mpi::point_to_point::Status {
    use mpi::traits::Source;
    let mut spins = 0u32;
    let t = std::time::Instant::now();
    let st = loop {
        if let Some(st) = p.immediate_probe_with_tag(tag as i32) {
            break st;
        }
        backoff(&mut spins);
    };
    WAIT_NS.fetch_add(t.elapsed().as_nanos() as u64, std::sync::atomic::Ordering::Relaxed);
    st
}

/// A message longer than the buffer its receiver holds for it.
fn too_long(from: usize, n: usize, cap: usize) -> crate::error::Error {
    crate::error::Error::invalid(format!("message from rank {from}: {n} bytes where at most {cap} were expected"))
}

/// Nanoseconds this process has spent waiting for messages to arrive
/// (point-to-point calls of [`MpiComm`]): time a peer was not ready.
pub static WAIT_NS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// [`WAIT_NS`] in seconds.
pub fn wait_seconds() -> f64 {
    WAIT_NS.load(std::sync::atomic::Ordering::Relaxed) as f64 * 1e-9
}

/// Spin briefly (a message that is about to arrive costs no sleep), then
/// sleep 50 microseconds per test.
#[inline]
fn backoff(spins: &mut u32) {
    *spins += 1;
    if *spins < 200 {
        std::hint::spin_loop();
    } else {
        std::thread::sleep(std::time::Duration::from_micros(50));
    }
}

/// Some ranks of a communicator as a communicator of their own (movie frame
/// groups): ranks are renumbered `0..members.len()`; messages go through
/// the parent's point-to-point calls with the ranks translated, and the
/// collectives are the trait's, built from them, so groups never wait for
/// one another. `abort` stops the whole job.
pub struct SubComm<'a> {
    parent: &'a dyn Comm,
    members: Vec<usize>,
    me: usize,
}

impl<'a> SubComm<'a> {
    /// The group of `parent`'s ranks `members` (which must hold the
    /// parent's own rank).
    pub fn new(parent: &'a dyn Comm, members: Vec<usize>) -> Result<SubComm<'a>> {
        let me = members
            .iter()
            .position(|&r| r == parent.rank())
            .ok_or_else(|| crate::error::Error::invalid("a rank outside its own group"))?;
        Ok(SubComm { parent, members, me })
    }
}

impl Comm for SubComm<'_> {
    fn rank(&self) -> usize {
        self.me
    }
    fn size(&self) -> usize {
        self.members.len()
    }
    fn send(&self, to: usize, tag: u32, data: &[u8]) -> Result<()> {
        self.parent.send(self.members[to], tag, data)
    }
    fn recv(&self, from: usize, tag: u32) -> Result<Vec<u8>> {
        self.parent.recv(self.members[from], tag)
    }
    fn sendrecv(&self, peer: usize, tag: u32, data: &[u8]) -> Result<Vec<u8>> {
        if peer == self.me {
            return Ok(data.to_vec());
        }
        self.parent.sendrecv(self.members[peer], tag, data)
    }
    fn sendrecv_pair(&self, to: usize, from: usize, tag: u32, data: &[u8]) -> Result<Vec<u8>> {
        self.parent.sendrecv_pair(self.members[to], self.members[from], tag, data)
    }
    fn sendrecv_into(&self, to: usize, from: usize, tag: u32, data: &[u8], into: &mut [u8]) -> Result<()> {
        self.parent.sendrecv_into(self.members[to], self.members[from], tag, data, into)
    }
    fn sendrecv_upto(&self, to: usize, from: usize, tag: u32, data: &[u8], into: &mut [u8]) -> Result<usize> {
        self.parent.sendrecv_upto(self.members[to], self.members[from], tag, data, into)
    }
    fn abort(&self, code: i32) -> ! {
        self.parent.abort(code)
    }
    fn describe(&self) -> String {
        format!("group of ranks {:?} of: {}", self.members, self.parent.describe())
    }
}
