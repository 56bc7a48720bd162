//! Compositing benchmark, run under MPI (`bash jobs/bench-composite.sh`):
//! for 1024^2, 2048^2 and 4096^2 images where every rank's partial image
//! covers the whole screen (the worst case), drawn everywhere ("dense") or
//! in 1/P of its columns ("sparse"), times binary swap and the tree
//! reduction with raw 24-byte pixels, the run-length encoding of clear
//! pixels (the default) and 16-byte grey pixels,
//! counts bytes sent per rank, and compares with the bandwidth
//! lower bound `2 N b (1 - 1/P) / B` (N pixels, b bytes per pixel, B the
//! point-to-point bandwidth measured by a ping-pong in the same run).

use brickcast::camera::PixelRect;
use brickcast::comm::{Comm, MpiComm, ReduceOp};
use brickcast::composite::{self, Strategy};
use brickcast::image::{PartialImage, Pixel};
use std::time::Instant;

fn main() {
    let comm = MpiComm::init().expect("run under mpirun");
    let (rank, p) = (comm.rank(), comm.size());
    // Ping-pong bandwidth between ranks 0 and 1 (16 MiB messages).
    let msg = vec![1u8; 16 << 20];
    let mut bw = [0.0];
    if p > 1 {
        comm.barrier().unwrap();
        let iters = 10;
        let t = Instant::now();
        for _ in 0..iters {
            if rank == 0 {
                comm.send(1, 9, &msg).unwrap();
                comm.recv(1, 9).unwrap();
            } else if rank == 1 {
                let m = comm.recv(0, 9).unwrap();
                comm.send(0, 9, &m).unwrap();
            }
        }
        if rank == 0 {
            bw[0] = (2 * iters * msg.len()) as f64 / t.elapsed().as_secs_f64();
        }
        comm.allreduce(&mut bw, ReduceOp::Max).unwrap();
    }
    // Concurrent exchange bandwidth: every rank swaps 16 MiB messages with
    // a partner at once (rank ^ 1; an odd last rank with rank 0's partner
    // idle), as binary swap's rounds do: bytes sent per rank per second.
    // With more ranks than cores this is what the cores can move, the
    // honest bound for an oversubscribed run.
    let mut bx = [0.0];
    if p > 1 {
        let partner = rank ^ 1;
        comm.barrier().unwrap();
        let iters = 10;
        let t = Instant::now();
        if partner < p {
            for _ in 0..iters {
                comm.sendrecv(partner, 10, &msg).unwrap();
            }
        }
        let mut el = [t.elapsed().as_secs_f64()];
        comm.allreduce(&mut el, ReduceOp::Max).unwrap();
        bx[0] = (iters * msg.len()) as f64 / el[0];
    }
    let b = std::mem::size_of::<Pixel>() as f64;
    if rank == 0 {
        println!("# brickcast compositing benchmark: P = {p}, {}", comm.describe());
        println!(
            "# ping-pong bandwidth {:.2} GB/s, concurrent pairwise exchange {:.2} GB/s per rank; pixel = {b} bytes; every partial image covers the screen (sparse: drawn in 1/P of its columns)",
            bw[0] / 1e9,
            bx[0] / 1e9
        );
        println!(
            "# bound = 2 N b (1 - 1/P) / ping-pong; xbound = N b (1 - 1/P) / exchange (sends and receives overlap); both for raw 24-byte pixels, whatever the wire"
        );
        println!(
            "{:>6} {:>4} {:>7} {:>14} {:>10} {:>12} {:>10} {:>8} {:>10} {:>8}",
            "N", "P", "case", "strategy", "time_s", "MB_sent/rank", "bound_s", "t/bound", "xbound_s", "t/xbound"
        );
    }
    let order: Vec<usize> = (0..p).collect();
    let sizes: Vec<usize> = std::env::var("BENCH_N")
        .ok()
        .map(|v| v.split(',').filter_map(|x| x.parse().ok()).collect())
        .unwrap_or(vec![1024, 2048, 4096]);
    // Two cases: "dense", every pixel of every partial image drawn; and
    // "sparse", each rank's pixels clear outside a band of columns 1/P of
    // the width (its own), as a slab decomposition seen side-on, so the
    // run-length encoding of clear pixels has something to skip. Each
    // strategy runs with it (the default) and without ("/raw").
    for n in sizes {
        let full = PixelRect::full(n, n);
        let v = 0.01 * (rank + 1) as f32;
        let drawn = Pixel { c: [v, v, v], t: [0.9, 0.9, 0.9] };
        let dense = PartialImage { rect: full, pixels: vec![drawn; n * n] };
        let (c0, c1) = (rank * n / p, (rank + 1) * n / p);
        let sparse = PartialImage {
            rect: full,
            pixels: (0..n * n).map(|i| if (c0..c1).contains(&(i % n)) { drawn } else { Pixel::CLEAR }).collect(),
        };
        // Wires: "/raw" (24-byte pixels), the default (run-length encoded
        // where shorter) and "/grey" (16-byte pixels, as grey-opacity
        // renders send them: these images' transmittances are equal).
        let wires = [
            ("/raw", composite::Wire { rle: false, grey: false }),
            ("", composite::Wire::default()),
            ("/grey", composite::Wire { rle: true, grey: true }),
        ];
        let cases: Vec<_> = [("dense", &dense), ("sparse", &sparse)]
            .into_iter()
            .flat_map(|(c, img)| wires.map(|(w, wire)| (c, img, w, wire)))
            .collect();
        for (strat, &(case, local, label, wire)) in
            [Strategy::BinarySwap, Strategy::Tree].into_iter().flat_map(|s| cases.iter().map(move |c| (s, c)))
        {
            let mut stats = composite::Stats::default();
            let input = local.clone();
            comm.barrier().unwrap();
            let t = Instant::now();
            let _piece = composite::composite_with(&comm, input, full, &order, strat, wire, &mut stats).unwrap();
            let mut el = [t.elapsed().as_secs_f64()];
            comm.allreduce(&mut el, ReduceOp::Max).unwrap();
            let mut sent = [stats.bytes_sent as f64];
            comm.allreduce(&mut sent, ReduceOp::Max).unwrap();
            let bound = if bw[0] > 0.0 { 2.0 * (n * n) as f64 * b * (1.0 - 1.0 / p as f64) / bw[0] } else { 0.0 };
            let xbound = if bx[0] > 0.0 { (n * n) as f64 * b * (1.0 - 1.0 / p as f64) / bx[0] } else { 0.0 };
            if rank == 0 {
                println!(
                    "{n:>6} {p:>4} {case:>7} {:>14} {:>10.4} {:>12.1} {:>10.4} {:>8.2} {:>10.4} {:>8.2}",
                    format!("{strat:?}{label}"),
                    el[0],
                    sent[0] / 1e6,
                    bound,
                    if bound > 0.0 { el[0] / bound } else { 0.0 },
                    xbound,
                    if xbound > 0.0 { el[0] / xbound } else { 0.0 }
                );
            }
        }
    }
}
