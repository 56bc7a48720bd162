//! `brickcast-gen uniform N OUT.h5` / `brickcast-gen amr N OUT.h5`: synthetic
//! float32 datasets for the end-to-end benchmark (`jobs/bench-e2e.sh`).
//!
//! * uniform: one `(N, N, N)` dataset `/density` (open it as `OUT.h5:/density`);
//! * amr: a `ytpeer-grids-v1` file of three levels, each grid N^3/8 cells
//!   (level 0 (N/2)^3 over the domain, level 1 on [1/4, 3/4]^3, level 2 on
//!   [3/8, 5/8]^3), about as many cells as N^3 / 2.
//!
//! `brickcast-gen membw MB` prints the memory bandwidth (GB/s, bytes read +
//! bytes written) of copying an MB-megabyte float32 array with every
//! thread: the bound a brick build that reads the field once and writes the
//! vertices once is measured against.
//!
//! The field is a smooth positive blob with structure on several scales,
//! spanning about three decades (rendered in log10 by default).

use ndarray::Array3;

fn field(x: f64, y: f64, z: f64) -> f32 {
    let r2 = (x - 0.5).powi(2) + (y - 0.5).powi(2) + (z - 0.5).powi(2);
    let ripple = 1.0 + 0.3 * (23.0 * x).sin() * (17.0 * y).cos() * (11.0 * z).sin();
    ((-r2 * 40.0).exp() * 1000.0 * ripple + 1.0) as f32
}

fn grid(n: [usize; 3], lo: f64, hi: f64) -> Array3<f32> {
    let h = (hi - lo) / n[0] as f64;
    Array3::from_shape_fn((n[2], n[1], n[0]), |(k, j, i)| {
        field(lo + (i as f64 + 0.5) * h, lo + (j as f64 + 0.5) * h, lo + (k as f64 + 0.5) * h)
    })
}

/// Best of five copies of `mb` megabytes, over all rayon threads: GB/s of
/// traffic (read + write).
fn membw(mb: usize) -> f64 {
    use rayon::prelude::*;
    let n = mb * 1_000_000 / 4;
    let src: Vec<f32> = (0..n).map(|i| i as f32).collect();
    let mut dst = vec![0f32; n];
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t = std::time::Instant::now();
        dst.par_chunks_mut(1 << 16).zip(src.par_chunks(1 << 16)).for_each(|(d, s)| d.copy_from_slice(s));
        best = best.min(t.elapsed().as_secs_f64());
    }
    assert_eq!(dst[n - 1], src[n - 1]);
    2.0 * (n * 4) as f64 / best / 1e9
}

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    if a.len() == 3 && a[1] == "membw" {
        println!("{:.2}", membw(a[2].parse()?));
        return Ok(());
    }
    if a.len() != 4 {
        anyhow::bail!("usage: brickcast-gen uniform|amr N OUT.h5");
    }
    let n: usize = a[2].parse()?;
    brickcast::data::h5util::disable_file_locking();
    let f = hdf5::File::create(&a[3])?;
    match a[1].as_str() {
        "uniform" => {
            f.new_dataset_builder().with_data(&grid([n; 3], 0.0, 1.0)).create("density")?;
        }
        "amr" => {
            let s = |v: &str| v.parse::<hdf5::types::VarLenUnicode>().unwrap();
            f.new_attr::<hdf5::types::VarLenUnicode>().create("format")?.write_scalar(&s("ytpeer-grids-v1"))?;
            f.new_attr::<hdf5::types::VarLenUnicode>().create("array_order")?.write_scalar(&s("zyx"))?;
            f.new_attr::<hdf5::types::VarLenUnicode>().create("field_name")?.write_scalar(&s("density"))?;
            f.new_attr::<f64>().shape(3).create("domain_left_edge")?.write(&[0.0, 0.0, 0.0])?;
            f.new_attr::<f64>().shape(3).create("domain_right_edge")?.write(&[1.0, 1.0, 1.0])?;
            let m = n / 2;
            f.new_attr::<i64>().shape(3).create("domain_dimensions")?.write(&[m as i64; 3])?;
            f.new_attr::<i64>().create("refine_by")?.write_scalar(&2i64)?;
            f.new_attr::<i64>().create("num_grids")?.write_scalar(&3i64)?;
            let g = f.create_group("grids")?;
            for (l, lo, hi) in [(0i64, 0.0, 1.0), (1, 0.25, 0.75), (2, 0.375, 0.625)] {
                let gg = g.create_group(&format!("grid_{l:04}"))?;
                gg.new_attr::<i64>().create("level")?.write_scalar(&l)?;
                gg.new_attr::<f64>().shape(3).create("left_edge")?.write(&[lo; 3])?;
                gg.new_attr::<f64>().shape(3).create("right_edge")?.write(&[hi; 3])?;
                gg.new_attr::<i64>().shape(3).create("dimensions")?.write(&[m as i64; 3])?;
                gg.new_dataset_builder().with_data(&grid([m; 3], lo, hi)).create("density")?;
            }
        }
        k => anyhow::bail!("unknown kind '{k}' (uniform, amr)"),
    }
    Ok(())
}
