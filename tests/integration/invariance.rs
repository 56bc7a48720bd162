//! Invariances: refined == unrefined for a smooth field, no seams at level
//! boundaries with ghost zones, any thread count gives the same image.

use crate::common::*;
use glam::DVec3;

/// Smooth, positive, asymmetric.
fn smooth(x: f64, y: f64, z: f64) -> f64 {
    let g = |cx: f64, cy: f64, cz: f64, s: f64| {
        (-((x - cx).powi(2) + (y - cy).powi(2) + (z - cz).powi(2)) / (2.0 * s * s)).exp()
    };
    1e-2 * (1.0 + 0.5 * x + 0.3 * y) + g(0.5, 0.5, 0.5, 0.12) + 0.4 * g(0.6, 0.45, 0.52, 0.08)
}

fn tf() -> String {
    "layers n=5 w=0.02 cmap=viridis".into()
}

/// (uniform render, AMR render with ghost zones, AMR render without) along +z.
fn renders(res: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>, usize) {
    let dir = tempfile::tempdir().unwrap();
    let (pu, pa) = (dir.path().join("u.h5"), dir.path().join("a.h5"));
    // The uniform grid has the finest AMR resolution everywhere (1/128).
    uniform_file(&pu, 128, &smooth);
    nested_file(&pa, 32, &smooth);
    let cam = camera(DVec3::Z, DVec3::Y, (0.9, 0.9), 1.0, res, res);
    let mut s = render_settings(pu.to_str().unwrap(), cam.clone());
    s.tf = Some(tf());
    s.bounds = Some((-2.0, 0.2));
    // Many samples per cell: the quadrature error of the first-order update
    // changes where the cell size does (more samples per length in finer
    // cells); at 32 samples it is far below the interpolation effects.
    s.samples_per_cell = 32;
    let to64 = |img: brickcast::image::RgbaImage| img.data.iter().map(|&v| v as f64).collect::<Vec<_>>();
    let u = to64(render(&s));
    s.data.dataset = pa.to_str().unwrap().to_string();
    let g = to64(render(&s));
    s.data.ghost_zones = false;
    let ng = to64(render(&s));
    (u, g, ng, res)
}

#[test]
fn refined_equals_unrefined_for_smooth_field() {
    let (u, g, _, _) = renders(96);
    let errs = max_rel_to_peak(&g, &u, 4);
    eprintln!("AMR vs uniform, ghost zones: max error per channel / channel peak {errs:?}");
    // The coarse levels resolve the field at 1/32 and 1/64 instead of 1/128:
    // a second-order interpolation error of ~h^2 f''/8, about 1% of the
    // peak for this field. A wrong level, a covered cell used, or a missing
    // brick shows as tens of percent.
    for e in &errs[..3] {
        assert!(*e < 0.03, "AMR and uniform renders differ by {e:.3e} of the peak");
    }
}

/// A thin slice (one sample per pixel) through z = const: with a linear
/// colormap ramp, pixel red is proportional to the interpolated field there.
fn slice(dataset: &str, ghost: bool, res: usize) -> Vec<f64> {
    let mut cam = camera(DVec3::Z, DVec3::Y, (0.9, 0.9), 2e-4, res, 1);
    // Inside one finest cell in z (cells of 1/128 around z = 0.5).
    cam.center = Some(DVec3::new(0.5, 0.45, 0.5 + 0.4 / 128.0));
    let mut s = render_settings(dataset, cam);
    s.scaling = Some(brickcast::volume::Scaling::Linear);
    s.tf = Some("colormap lo=0 hi=1.2 scale=1 cmap=gray".into());
    s.bounds = Some((0.0, 1.2));
    s.samples_per_cell = 1;
    s.data.ghost_zones = ghost;
    render(&s).data.iter().step_by(4).map(|&v| v as f64).collect()
}

#[test]
fn ghost_zones_leave_no_seam_at_level_boundaries() {
    let dir = tempfile::tempdir().unwrap();
    let (pu, pa) = (dir.path().join("u.h5"), dir.path().join("a.h5"));
    // Waves resolved by 6+ cells on the coarsest level, curved at every face.
    let wave = |x: f64, y: f64, z: f64| {
        let tau = std::f64::consts::TAU;
        0.6 + 0.4 * (tau * x / 0.18 + 0.3).sin() * (tau * y / 0.25).cos() + 0.1 * z
    };
    uniform_file(&pu, 128, &wave);
    nested_file(&pa, 32, &wave);
    let res = 2880;
    let (g, ng) = (slice(pa.to_str().unwrap(), true, res), slice(pa.to_str().unwrap(), false, res));
    let u = slice(pu.to_str().unwrap(), true, res);
    // Right is -x looking along +z: column c is centred at x = 0.95 - (c + 1/2) 0.9/res.
    let col_of = |x: f64| ((0.95 - x) * res as f64 / 0.9 - 0.5).floor() as usize;
    let step = |v: &[f64], c: usize| (v[c + 1] - v[c]).abs();
    let peak = u.iter().cloned().fold(0.0, f64::max);
    let mut worst_no_ghost_ratio = 0.0f64;
    for x in [0.25, 0.375, 0.625, 0.75] {
        let c = col_of(x); // columns c and c+1 straddle the face
        let near = |v: &[f64]| step(v, c - 1).max(step(v, c + 1));
        let (sg, sn, su) = (step(&g, c), step(&ng, c), step(&u, c));
        eprintln!(
            "face x = {x}: step across it / peak: uniform {:.2e}, ghost {:.2e} (neighbours {:.2e}), no-ghost {:.2e} (neighbours {:.2e})",
            su / peak, sg / peak, near(&g) / peak, sn / peak, near(&ng) / peak
        );
        // Continuous: the step across the face is like its neighbours' steps.
        assert!(
            sg <= 1.5 * near(&g) + 1e-6 * peak,
            "seam at x = {x} with ghost zones: step {sg:.3e} vs neighbours {:.3e}",
            near(&g)
        );
        worst_no_ghost_ratio = worst_no_ghost_ratio.max(sn / near(&ng));
    }
    // yt's extrapolated faces jump where the field is curved (why ghost zones
    // are the default): the same measure sees those seams.
    assert!(worst_no_ghost_ratio > 5.0, "expected a no-ghost seam: worst step ratio {worst_no_ghost_ratio:.2}");
}

#[test]
fn one_and_two_threads_give_bit_identical_images() {
    let mut s = render_settings("demo", camera(DVec3::new(0.3, -1.0, 0.6), DVec3::Z, (0.8, 0.8), 0.8, 120, 96));
    s.scaling = None;
    let pool = |n: usize| rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
    let a = pool(1).install(|| render(&s));
    let b = pool(2).install(|| render(&s));
    assert!(a.data.iter().any(|&v| v > 0.0));
    assert!(a.data.iter().zip(&b.data).all(|(x, y)| x.to_bits() == y.to_bits()), "thread count changed the image");
    s.grey_opacity = true;
    let a = pool(1).install(|| render(&s));
    let b = pool(3).install(|| render(&s));
    assert!(a.data.iter().zip(&b.data).all(|(x, y)| x.to_bits() == y.to_bits()), "thread count changed the grey image");
}

#[test]
fn simd_and_portable_kernels_agree() {
    use brickcast::kdtree::{self, KdTree};
    use brickcast::raycast::{self, PathUnit, RenderOptions};
    use brickcast::volume::{Contents, Scaling, Volume, VolumeOptions};
    let ds = brickcast::data::open("demo").unwrap();
    let cam = camera(DVec3::new(1.0, 0.4, 0.7), DVec3::Z, (0.7, 0.7), 0.7, 80, 64).resolve(&ds.hierarchy).unwrap();
    let tree = KdTree::build(&ds.hierarchy, kdtree::domain_fine(&ds.hierarchy), 32);
    let vol = Volume::build(
        &ds,
        tree,
        VolumeOptions {
            field: "density".into(),
            scaling: Scaling::Log10,
            ghost_zones: true,
            contents: Contents { vertices: true, cells: false, stats: false },
        },
    )
    .unwrap();
    // The SIMD kernel must be the one that runs where the CPU has it; a
    // machine without AVX2+FMA fails here unless BRICKCAST_ALLOW_PORTABLE=1
    // says the portable kernel is expected.
    let cpu_has = std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma");
    let allow_portable = std::env::var("BRICKCAST_ALLOW_PORTABLE").map(|v| v == "1").unwrap_or(false);
    assert!(
        cpu_has || allow_portable,
        "this CPU lacks AVX2+FMA, so the SIMD kernel cannot be tested (set BRICKCAST_ALLOW_PORTABLE=1 to accept)"
    );
    let env = raycast::SimdChoice::from_env().unwrap();
    let fast_opt = RenderOptions { simd: env.resolve(), ..RenderOptions::new(5, PathUnit::Code) };
    let port_opt = RenderOptions { simd: raycast::SimdChoice::Portable.resolve(), ..fast_opt.clone() };
    let avx2_opt = RenderOptions { simd: env.min(raycast::SimdChoice::Avx2).resolve(), ..fast_opt.clone() };
    let has_512 = std::arch::is_x86_feature_detected!("avx512f");
    if cpu_has && std::env::var("BRICKCAST_SIMD").is_err() {
        assert_eq!(raycast::kernel_name(&fast_opt), if has_512 { "avx512" } else { "avx2+fma" });
        assert_eq!(raycast::kernel_name(&avx2_opt), "avx2+fma");
    }
    assert_eq!(raycast::kernel_name(&port_opt), "portable");
    for grey in [false, true] {
        let tf = brickcast::transfer::default_tf((-3.5, 2.1), grey, None).unwrap().lookup();
        let rect = brickcast::camera::PixelRect::full(80, 64);
        let (fast, fast_st) = raycast::render_counted(&vol, &cam, &tf, &fast_opt, rect, None, None).unwrap();
        let (port, port_st) = raycast::render_counted(&vol, &cam, &tf, &port_opt, rect, None, None).unwrap();
        let rows = |st: raycast::KernelCounts| [st.simd_rows, st.portable_rows];
        let (fast_rows, port_rows) = (rows(fast_st), rows(port_st));
        assert_eq!(port_rows, [0, 64], "the portable render ran the portable kernel on every row");
        if raycast::kernel_name(&fast_opt) != "portable" {
            assert_eq!(fast_rows, [64, 0], "the default render ran a SIMD kernel on every row");
        }
        // AVX-512 does per lane what AVX2 does: the same bits.
        if raycast::kernel_name(&fast_opt) != "avx512" {
            note_skip(&format!(
                "grey {grey}: the default kernel here is {}, so 'AVX-512 equals AVX2' compared it with itself",
                raycast::kernel_name(&fast_opt)
            ));
        }
        let avx2 = raycast::render(&vol, &cam, &tf, &avx2_opt, rect).unwrap();
        assert!(fast.pixels.iter().any(|p| p.c[0] > 0.0));
        for (i, (a, b)) in fast.pixels.iter().zip(&avx2.pixels).enumerate() {
            assert!(
                a.c.iter().chain(&a.t).map(|x| x.to_bits()).eq(b.c.iter().chain(&b.t).map(|x| x.to_bits())),
                "grey {grey} pixel {i}: {} kernel {a:?}, avx2+fma {b:?}",
                raycast::kernel_name(&fast_opt)
            );
        }
        let peak = port.pixels.iter().flat_map(|p| p.c).fold(0.0f32, f32::max);
        assert!(peak > 0.0);
        for (a, b) in fast.pixels.iter().zip(&port.pixels) {
            for ch in 0..3 {
                assert!((a.c[ch] - b.c[ch]).abs() <= 1e-6 * peak, "grey {grey}: {} vs {}", a.c[ch], b.c[ch]);
                assert!((a.t[ch] - b.t[ch]).abs() <= 1e-6, "grey {grey}: {} vs {}", a.t[ch], b.t[ch]);
            }
        }
    }
}

#[test]
fn leaf_only_hierarchy_has_no_seam_either() {
    // Athena++-style: no coarse cells under the fine ones. x < 0.5 is level
    // 0 (1/32), x > 0.5 only level 1 (1/64).
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("leaf.h5");
    let wave = |x: f64, y: f64, z: f64| {
        let tau = std::f64::consts::TAU;
        0.6 + 0.4 * (tau * x / 0.18 + 0.3).sin() * (tau * y / 0.25).cos() + 0.1 * z
    };
    let g0 = (
        0i64,
        [0.0, 0.0, 0.0],
        [0.5, 1.0, 1.0],
        [16usize, 32, 32],
        sample_grid([0.0; 3], [0.5, 1.0, 1.0], [16, 32, 32], &wave),
    );
    let g1 = (
        1i64,
        [0.5, 0.0, 0.0],
        [1.0, 1.0, 1.0],
        [32usize, 64, 64],
        sample_grid([0.5, 0.0, 0.0], [1.0; 3], [32, 64, 64], &wave),
    );
    write_grid_file(&p, [32, 32, 32], &[g0, g1]);
    let res = 2880;
    let v = slice(p.to_str().unwrap(), true, res);
    let c = ((0.95 - 0.5) * res as f64 / 0.9 - 0.5).floor() as usize;
    let step = |k: usize| (v[k + 1] - v[k]).abs();
    let near = step(c - 1).max(step(c + 1));
    eprintln!("leaf-only face x = 0.5: step {:.3e}, neighbours {near:.3e}", step(c));
    assert!(step(c) <= 1.5 * near + 1e-9, "seam at a leaf-only level face: {:.3e} vs {near:.3e}", step(c));
    let vn = slice(p.to_str().unwrap(), false, res);
    let stepn = |k: usize| (vn[k + 1] - vn[k]).abs();
    assert!(stepn(c) > 3.0 * stepn(c - 1).max(stepn(c + 1)), "no-ghost should show the face");
}

/// `BRICKCAST_SIMD` forces each path this CPU has (the debug line names the
/// kernel that ran), AVX2 and AVX-512 give the same bits and the portable
/// kernel the same image to 1e-6 of the peak; a path it lacks is refused
/// (`bad_input::*`). Under `CI=true` a path this CPU lacks is listed.
#[test]
fn every_simd_path_this_cpu_has_can_be_forced() {
    use brickcast::raycast::SimdChoice;
    let dir = tempfile::tempdir().unwrap();
    let mut images = Vec::new();
    for (value, choice, kernel) in [
        ("portable", SimdChoice::Portable, "portable"),
        ("avx2", SimdChoice::Avx2, "avx2+fma"),
        ("avx512", SimdChoice::Avx512, "avx512"),
    ] {
        if choice.available().is_err() {
            note_skip(&format!("invariance::every_simd_path: this CPU has no {value} path"));
            continue;
        }
        let raw = dir.path().join(format!("{value}.npy"));
        let mut cmd = brickcast_cmd(0, &["render", "demo", "--resolution", "48x40", "--raw", raw.to_str().unwrap()]);
        cmd.env("BRICKCAST_SIMD", value).env("BRICKCAST_LOG", "debug");
        let out = output_bounded(cmd, 120.0);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{value}: {err}");
        assert!(
            err.contains(&format!("sampling kernel: {kernel}")),
            "BRICKCAST_SIMD={value} ran another kernel: {err}"
        );
        images.push((value, read_npy(&raw).1));
    }
    let (_, portable) = &images[0];
    for (value, img) in &images[1..] {
        assert_same_image(value, &[40, 48, 4], img, &[40, 48, 4], portable, 1e-6);
    }
    if images.len() == 3 {
        assert!(
            images[1].1.iter().zip(&images[2].1).all(|(a, b)| a.to_bits() == b.to_bits()),
            "avx2 and avx512 differ"
        );
    }
}
