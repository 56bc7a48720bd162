//! The embedded demo dataset: a synthetic disk galaxy (exponential disk with
//! two logarithmic spiral arms, a bulge, a cored halo and star-forming
//! clumps) on a 4-level AMR hierarchy, generated in memory.
//!
//! Deterministic: the hierarchy and every cell value are pure functions of
//! position (cell centres), so any rank can produce any grid's data without
//! a file. Density spans about six decades (1e-4 to 1e2, code units).

use crate::amr::{ByteCounter, Cells, Dataset, FieldSource, GridMeta, Hierarchy, IBox};
use crate::error::{Error, Result};
use glam::DVec3;

/// Cells per axis of every demo grid.
const BLOCK: i64 = 16;
/// Root lattice: 32^3 cells over the unit cube.
const ROOT: i64 = 32;
/// Refinement thresholds on density for levels 1, 2, 3.
const THRESHOLDS: [f64; 3] = [0.02, 0.6, 4.0];

/// Star-forming clumps: (radius in the disk, azimuth offset along the arm, amplitude, sigma).
fn clumps() -> Vec<(DVec3, f64, f64)> {
    // A tiny LCG so the positions are reproducible everywhere.
    let mut s: u64 = 0x2545_F491_4F6C_DD1D;
    let mut rnd = move || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((s >> 11) as f64) / ((1u64 << 53) as f64)
    };
    let (e1, e2, _) = disk_frame();
    let mut out = Vec::new();
    for k in 0..14 {
        let r = 0.07 + 0.17 * rnd();
        let arm = if k % 2 == 0 { 0.0 } else { std::f64::consts::PI };
        let phi = arm + (r / 0.02).ln() / PITCH_TAN + 0.25 * (rnd() - 0.5);
        let pos = DVec3::splat(0.5) + r * (phi.cos() * e1 + phi.sin() * e2);
        out.push((pos, 8.0 + 40.0 * rnd(), 0.004 + 0.006 * rnd()));
    }
    out
}

const PITCH_TAN: f64 = 0.36; // tan of a ~20 degree pitch angle

/// Orthonormal frame of the (tilted) disk: two in-plane axes and the normal.
fn disk_frame() -> (DVec3, DVec3, DVec3) {
    let n = DVec3::new(0.25, -0.35, 1.0).normalize();
    let e1 = n.cross(DVec3::Y).normalize();
    let e2 = n.cross(e1);
    (e1, e2, n)
}

/// The demo's density field at a point.
pub struct Galaxy {
    frame: (DVec3, DVec3, DVec3),
    clumps: Vec<(DVec3, f64, f64)>,
}

impl Galaxy {
    pub fn new() -> Self {
        Galaxy { frame: disk_frame(), clumps: clumps() }
    }

    pub fn density(&self, x: DVec3) -> f64 {
        let p = x - DVec3::splat(0.5);
        let (e1, e2, n) = self.frame;
        let (u, v, w) = (p.dot(e1), p.dot(e2), p.dot(n));
        let r_cyl = (u * u + v * v).sqrt();
        let r = p.length();
        let phi = v.atan2(u);
        let arms = 1.0 + 0.8 * (2.0 * (phi - (r_cyl.max(1e-3) / 0.02).ln() / PITCH_TAN)).cos();
        let h = (w * w + 0.004 * 0.004).sqrt();
        let disk = 30.0 * (-r_cyl / 0.07).exp() * (-h / 0.012).exp() * arms * (-(r_cyl / 0.32).powi(8)).exp();
        let bulge = 120.0 * (-(r / 0.02)).exp();
        let halo = 0.4 / (1.0 + (r / 0.05).powi(2)).powf(1.5);
        let mut rho = 1e-4 + halo + bulge + disk;
        for (c, a, s) in &self.clumps {
            let d2 = (x - *c).length_squared();
            rho += a * (-d2 / (2.0 * s * s)).exp();
        }
        rho
    }

    /// Temperature: hot, diffuse halo; cold, dense disk (pressure balance-ish).
    pub fn temperature(&self, x: DVec3) -> f64 {
        let rho = self.density(x);
        1e4 + 2e6 / (1.0 + (rho / 0.01).powf(0.8))
    }
}

impl Default for Galaxy {
    fn default() -> Self {
        Self::new()
    }
}

struct DemoSource {
    galaxy: Galaxy,
    hierarchy: Hierarchy,
    bytes: ByteCounter,
}

impl FieldSource for DemoSource {
    fn read_box_cells(&self, grid: &GridMeta, field: &str, cells: &IBox) -> Result<Cells> {
        let f: fn(&Galaxy, DVec3) -> f64 = match field {
            "density" => Galaxy::density,
            "temperature" => Galaxy::temperature,
            _ => {
                return Err(Error::UnknownField {
                    dataset: "demo".into(),
                    field: field.into(),
                    available: "density, temperature".into(),
                })
            }
        };
        let dx = self.hierarchy.cell_width(grid.level);
        let mut out = Vec::with_capacity(cells.volume() as usize);
        for k in cells.lo[2]..cells.hi[2] {
            for j in cells.lo[1]..cells.hi[1] {
                for i in cells.lo[0]..cells.hi[0] {
                    let x =
                        self.hierarchy.domain_left + DVec3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) * dx;
                    out.push(f(&self.galaxy, x));
                }
            }
        }
        self.bytes.add(8 * out.len() as u64);
        Ok(Cells::F64(out))
    }
    fn bytes_read(&self) -> u64 {
        self.bytes.get()
    }
}

/// Build the demo hierarchy: level 0 is 2^3 grids of 16^3; a 16^3 block of
/// level l+1 exists where its parent cells are all in level l grids and the
/// density at one of their centres exceeds the level's threshold.
pub fn open() -> Result<Dataset> {
    let galaxy = Galaxy::new();
    let mut grids: Vec<(String, u32, DVec3, DVec3, [usize; 3])> = Vec::new();
    let mut level_boxes: Vec<Vec<IBox>> = Vec::new();
    let mut l0 = Vec::new();
    for k in 0..ROOT / BLOCK {
        for j in 0..ROOT / BLOCK {
            for i in 0..ROOT / BLOCK {
                l0.push(IBox::new(
                    [i * BLOCK, j * BLOCK, k * BLOCK],
                    [(i + 1) * BLOCK, (j + 1) * BLOCK, (k + 1) * BLOCK],
                ));
            }
        }
    }
    level_boxes.push(l0);
    for (l, &thr) in THRESHOLDS.iter().enumerate() {
        let n_fine = ROOT << (l + 1);
        let dxc = 1.0 / (ROOT << l) as f64;
        let mut next = Vec::new();
        let nb = n_fine / BLOCK;
        for k in 0..nb {
            for j in 0..nb {
                for i in 0..nb {
                    let fine = IBox::new(
                        [i * BLOCK, j * BLOCK, k * BLOCK],
                        [(i + 1) * BLOCK, (j + 1) * BLOCK, (k + 1) * BLOCK],
                    );
                    let coarse = fine.coarsened(2);
                    // Proper nesting: the parent region lies inside level-l grids.
                    let nested =
                        level_boxes[l].iter().map(|b| b.intersect(&coarse).volume()).sum::<i64>() == coarse.volume();
                    if !nested {
                        continue;
                    }
                    let mut hot = false;
                    'scan: for ck in coarse.lo[2]..coarse.hi[2] {
                        for cj in coarse.lo[1]..coarse.hi[1] {
                            for ci in coarse.lo[0]..coarse.hi[0] {
                                let x = DVec3::new(ci as f64 + 0.5, cj as f64 + 0.5, ck as f64 + 0.5) * dxc;
                                if galaxy.density(x) > thr {
                                    hot = true;
                                    break 'scan;
                                }
                            }
                        }
                    }
                    if hot {
                        next.push(fine);
                    }
                }
            }
        }
        level_boxes.push(next);
    }
    for (l, boxes) in level_boxes.iter().enumerate() {
        let dx = 1.0 / (ROOT << l) as f64;
        for (n, b) in boxes.iter().enumerate() {
            let le = DVec3::new(b.lo[0] as f64, b.lo[1] as f64, b.lo[2] as f64) * dx;
            let re = DVec3::new(b.hi[0] as f64, b.hi[1] as f64, b.hi[2] as f64) * dx;
            grids.push((format!("L{l}_{n:04}"), l as u32, le, re, [BLOCK as usize; 3]));
        }
    }
    let mut h = Hierarchy::new(
        "demo",
        DVec3::ZERO,
        DVec3::ONE,
        [ROOT; 3],
        vec![2],
        grids,
        vec!["density".into(), "temperature".into()],
    )?;
    h.notes.push(("format".into(), "embedded synthetic disk galaxy (no file)".into()));
    // The galaxy (disk radius ~0.3) rather than the whole box.
    h.focus = Some((DVec3::splat(0.5), 0.75));
    h.notes.push(("units".into(), "code units (density ~1e-4..1e2, length: domain = unit cube)".into()));
    let source = DemoSource { galaxy, hierarchy: h.clone(), bytes: ByteCounter::default() };
    Ok(Dataset { hierarchy: h, source: Box::new(source) })
}
