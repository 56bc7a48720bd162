//! Per-phase timings and counters of one rank (read, build, render,
//! composite, write), reported by rank 0 for all ranks.

use std::time::Instant;

/// Timings of the pipeline's phases on one rank, in seconds.
#[derive(Clone, Debug, Default)]
pub struct Telemetry {
    pub phases: Vec<(&'static str, f64)>,
    pub bytes_read: u64,
    pub bricks: usize,
    pub cells: u64,
    pub samples: u64,
    pub bytes_sent: u64,
    pub peak_image_bytes: u64,
    /// Bytes the kernel delivered to this process's read calls so far
    /// (`/proc/self/io` `rchar`: field data, metadata, everything).
    pub os_bytes_read: u64,
    /// Brick builds of the run (one per render or movie: the data is read
    /// and the bricks built once, whatever the number of frames).
    pub builds: u64,
    /// Frames rendered (one per image, eye or movie frame).
    pub frames: u64,
    /// What the sampling kernel did in this rank's renders (their
    /// [`crate::raycast::KernelCounts`] added up).
    pub kernel: crate::raycast::KernelCounts,
    /// Seconds the main thread waited for peers' messages (in "composite").
    pub wait_s: f64,
}

/// This process's `rchar` from `/proc/self/io` (0 where there is none).
pub fn os_bytes_read() -> u64 {
    std::fs::read_to_string("/proc/self/io")
        .ok()
        .and_then(|t| t.lines().find_map(|l| l.strip_prefix("rchar:").and_then(|v| v.trim().parse().ok())))
        .unwrap_or(0)
}

impl Telemetry {
    /// Time `f` as phase `name` (phases of the same name add up).
    pub fn time<T>(&mut self, name: &'static str, f: impl FnOnce() -> T) -> T {
        let t = Instant::now();
        let r = f();
        let dt = t.elapsed().as_secs_f64();
        if let Some(p) = self.phases.iter_mut().find(|p| p.0 == name) {
            p.1 += dt;
        } else {
            self.phases.push((name, dt));
        }
        r
    }

    pub fn get(&self, name: &str) -> f64 {
        self.phases.iter().find(|p| p.0 == name).map(|p| p.1).unwrap_or(0.0)
    }

    /// Phase names in pipeline order.
    pub const PHASES: [&'static str; 6] = ["load", "read+build", "render", "composite", "write", "total"];

    /// Flatten to numbers for a gather: the phases in [`Self::PHASES`] order, then counters.
    pub fn to_vec(&self) -> Vec<f64> {
        let mut v: Vec<f64> = Self::PHASES.iter().map(|p| self.get(p)).collect();
        v.extend([
            self.bytes_read as f64,
            self.bricks as f64,
            self.cells as f64,
            self.bytes_sent as f64,
            self.peak_image_bytes as f64,
            self.os_bytes_read as f64,
            self.builds as f64,
            self.frames as f64,
        ]);
        v
    }

    /// A table of all ranks' numbers (rows from [`Self::to_vec`]).
    pub fn table(rows: &[Vec<f64>]) -> String {
        let mut s = String::from(
            "rank  load_s  build_s  render_s  comp_s  write_s  total_s   MB_read  bricks     cells  MB_sent  img_MB   OS_MB   amp  builds  frames\n",
        );
        for (r, v) in rows.iter().enumerate() {
            s.push_str(&format!(
                "{r:>4} {:>7.3} {:>8.3} {:>9.3} {:>7.3} {:>8.3} {:>8.3} {:>9.4} {:>7} {:>9} {:>8.2} {:>7.2} {:>7.2} {:>5.2} {:>7} {:>7}\n",
                v[0],
                v[1],
                v[2],
                v[3],
                v[4],
                v[5],
                v[6] / 1e6,
                v[7] as u64,
                v[8] as u64,
                v[9] / 1e6,
                v[10] / 1e6,
                v[11] / 1e6,
                if v[6] > 0.0 { v[11] / v[6] } else { 0.0 },
                v[12] as u64,
                v[13] as u64
            ));
        }
        s
    }
}
