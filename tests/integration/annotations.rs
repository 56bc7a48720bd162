//! Annotations (issue 7): lines land where the projection puts them, are
//! hidden behind opaque gas and shown in front of it, and are the same for
//! any rank count.

use crate::common::*;
use glam::DVec3;
use std::path::Path;

/// A grid file of one `n`^3 grid over the box [lo, hi] holding `v` everywhere.
fn box_file(path: &Path, lo: [f64; 3], hi: [f64; 3], n: usize, f: &dyn Fn(f64, f64, f64) -> f64) {
    brickcast::data::h5util::disable_file_locking();
    let file = hdf5::File::create(path).unwrap();
    let s = |v: &str| v.parse::<hdf5::types::VarLenUnicode>().unwrap();
    let a = |k: &str, v: &str| {
        file.new_attr::<hdf5::types::VarLenUnicode>().create(k).unwrap().write_scalar(&s(v)).unwrap()
    };
    a("format", "ytpeer-grids-v1");
    a("array_order", "zyx");
    a("field_name", "density");
    file.new_attr::<f64>().shape(3).create("domain_left_edge").unwrap().write(&lo).unwrap();
    file.new_attr::<f64>().shape(3).create("domain_right_edge").unwrap().write(&hi).unwrap();
    file.new_attr::<i64>().shape(3).create("domain_dimensions").unwrap().write(&[n as i64; 3]).unwrap();
    file.new_attr::<i64>().create("refine_by").unwrap().write_scalar(&2i64).unwrap();
    file.new_attr::<i64>().create("num_grids").unwrap().write_scalar(&1i64).unwrap();
    let g = file.create_group("grids").unwrap().create_group("grid_0000").unwrap();
    g.new_attr::<i64>().create("level").unwrap().write_scalar(&0i64).unwrap();
    g.new_attr::<f64>().shape(3).create("left_edge").unwrap().write(&lo).unwrap();
    g.new_attr::<f64>().shape(3).create("right_edge").unwrap().write(&hi).unwrap();
    g.new_attr::<i64>().shape(3).create("dimensions").unwrap().write(&[n as i64; 3]).unwrap();
    let vals = sample_grid(lo, hi, [n; 3], f);
    let arr = ndarray::Array3::from_shape_vec((n, n, n), vals).unwrap();
    g.new_dataset_builder().with_data(&arr).create("density").unwrap();
}

fn raw(args: &[&str], ranks: usize) -> (usize, usize, Vec<f64>) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("a.npy");
    let mut a = args.to_vec();
    a.extend(["--raw", out.to_str().unwrap()]);
    if ranks <= 1 {
        let r = run_bounded(brickcast_cmd(0, &a), 300.0);
        assert_eq!(r.code, Some(0), "{}", r.stderr);
    } else {
        let o = crate::distributed::mpirun(ranks, &a);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let (shape, v) = read_npy(&out);
    (shape[1], shape[0], v)
}

/// The plane-parallel pixel (col, row) of point p: docs/conventions.md.
fn pixel(p: DVec3, c: DVec3, n: DVec3, north: DVec3, w: (f64, f64), nx: usize, ny: usize) -> (f64, f64) {
    let f = n.normalize();
    let up = (north - north.dot(f) * f).normalize();
    let right = f.cross(up);
    let d = p - c;
    ((d.dot(right) + w.0 / 2.0) * nx as f64 / w.0 - 0.5, (w.1 / 2.0 - d.dot(up)) * ny as f64 / w.1 - 0.5)
}

fn lit_near(v: &[f64], nx: usize, ny: usize, (c, r): (f64, f64), thresh: f64) -> bool {
    for dr in -1i64..=1 {
        for dc in -1i64..=1 {
            let (cc, rr) = (c.round() as i64 + dc, r.round() as i64 + dr);
            if cc >= 0
                && rr >= 0
                && (cc as usize) < nx
                && (rr as usize) < ny
                && v[(rr as usize * nx + cc as usize) * 4] > thresh
            {
                return true;
            }
        }
    }
    false
}

#[test]
fn domain_box_corners_land_on_their_projections_for_a_non_cubic_domain() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("slabby.h5");
    let (lo, hi) = ([0.0, 0.0, 0.0], [2.0, 1.0, 0.5]);
    box_file(&data, lo, hi, 8, &|_, _, _| 0.0);
    let (c, n, north, w, nx, ny) =
        (DVec3::new(1.0, 0.5, 0.25), DVec3::new(0.4, 0.7, 0.5), DVec3::Z, (2.6, 1.95), 160, 120);
    let (gx, gy, v) = raw(
        &[
            "render",
            data.to_str().unwrap(),
            "--center",
            "1,0.5,0.25",
            "--normal",
            "0.4,0.7,0.5",
            "--north",
            "0,0,1",
            "--width",
            "2.6,1.95",
            "--depth",
            "4",
            "--resolution",
            "160x120",
            "--linear",
            "--bounds",
            "0.5,1",
            "--draw-domain",
        ],
        0,
    );
    assert_eq!((gx, gy), (nx, ny));
    let peak = v.chunks(4).fold(0.0f64, |m, p| m.max(p[0]));
    assert!(peak > 0.5, "the box is drawn (peak {peak})");
    let mut pts = Vec::new();
    for i in 0..8 {
        let p = DVec3::new(
            if i & 1 == 0 { lo[0] } else { hi[0] },
            if i & 2 == 0 { lo[1] } else { hi[1] },
            if i & 4 == 0 { lo[2] } else { hi[2] },
        );
        let px = pixel(p, c, n, north, w, nx, ny);
        assert!(lit_near(&v, nx, ny, px, 0.3 * peak), "corner {p:?} predicted at {px:?} is not drawn");
        pts.push(px);
    }
    // The drawing's extent is the corners' extent (+-1 pixel), and a pixel
    // far from every edge is dark.
    let lit: Vec<(usize, usize)> =
        (0..ny).flat_map(|r| (0..nx).map(move |c| (c, r))).filter(|&(c, r)| v[(r * nx + c) * 4] > 0.3 * peak).collect();
    let ext = |f: &dyn Fn(&(f64, f64)) -> f64| {
        pts.iter().map(f).fold((f64::INFINITY, f64::NEG_INFINITY), |a, x| (a.0.min(x), a.1.max(x)))
    };
    let (c0, c1) = ext(&|p| p.0);
    let (r0, r1) = ext(&|p| p.1);
    let lc0 = lit.iter().map(|p| p.0).min().unwrap() as f64;
    let lc1 = lit.iter().map(|p| p.0).max().unwrap() as f64;
    let lr0 = lit.iter().map(|p| p.1).min().unwrap() as f64;
    let lr1 = lit.iter().map(|p| p.1).max().unwrap() as f64;
    for (a, b, what) in [(lc0, c0, "left"), (lc1, c1, "right"), (lr0, r0, "top"), (lr1, r1, "bottom")] {
        assert!((a - b).abs() <= 1.5, "{what}: drawn to {a}, corners project to {b:.2}");
    }
    let centre = pixel(DVec3::new(1.0, 0.5, 0.25), c, n, north, w, nx, ny);
    assert!(!lit_near(&v, nx, ny, centre, 0.05 * peak), "the box's centre is not drawn on");
}

#[test]
fn grid_outlines_of_amr3_match_its_grid_edges() {
    let Some(data) = shared_path("reference/data/amr3.h5") else { return };
    let ds = brickcast::data::open(data.to_str().unwrap()).unwrap();
    let (nx, ny) = (200, 200);
    // Face-on along -z: x to the right, y up; bounds where amr3 has no
    // values, so only the lines show.
    let (c, n, north, w) = (DVec3::splat(0.5), DVec3::new(0.0, 0.0, -1.0), DVec3::Y, (1.0, 1.0));
    let (_, _, v) = raw(
        &[
            "render",
            data.to_str().unwrap(),
            "--center",
            "0.5,0.5,0.5",
            "--normal",
            "0,0,-1",
            "--north",
            "0,1,0",
            "--width",
            "1",
            "--depth",
            "2",
            "--resolution",
            "200",
            "--linear",
            "--bounds",
            "100,101",
            "--draw-grids",
            "--line-width",
            "1",
        ],
        0,
    );
    let peak = v.chunks(4).fold(0.0f64, |m, p| m.max(p[0].max(p[1]).max(p[2])));
    let bright = |px: (f64, f64)| {
        let (cc, rr) = (px.0.round() as usize, px.1.round() as usize);
        let mut m = 0.0f64;
        for r in rr.saturating_sub(1)..=(rr + 1).min(ny - 1) {
            for cl in cc.saturating_sub(1)..=(cc + 1).min(nx - 1) {
                let p = &v[(r * nx + cl) * 4..(r * nx + cl) * 4 + 3];
                m = m.max(p[0].max(p[1]).max(p[2]));
            }
        }
        m
    };
    let mut checked = 0;
    for g in &ds.hierarchy.grids {
        let (a, b) = (g.left_edge, g.right_edge);
        for k in 1..8 {
            let s = k as f64 / 8.0;
            for p in [
                DVec3::new(a.x + s * (b.x - a.x), a.y, 0.5),
                DVec3::new(a.x + s * (b.x - a.x), b.y, 0.5),
                DVec3::new(a.x, a.y + s * (b.y - a.y), 0.5),
                DVec3::new(b.x, a.y + s * (b.y - a.y), 0.5),
            ] {
                let px = pixel(p, c, n, north, w, nx, ny);
                assert!(bright(px) > 0.3 * peak, "grid {} edge point {p:?} (pixel {px:?}) not drawn", g.name);
                checked += 1;
            }
        }
    }
    assert!(checked >= 28 * ds.hierarchy.grids.len());
    // Pixels 4+ pixels from every grid edge are dark.
    let edges_x: Vec<f64> = ds.hierarchy.grids.iter().flat_map(|g| [g.left_edge.x, g.right_edge.x]).collect();
    let edges_y: Vec<f64> = ds.hierarchy.grids.iter().flat_map(|g| [g.left_edge.y, g.right_edge.y]).collect();
    let mut dark = 0;
    for r in (0..ny).step_by(7) {
        for cl in (0..nx).step_by(7) {
            let (x, y) = ((cl as f64 + 0.5) / nx as f64, 1.0 - (r as f64 + 0.5) / ny as f64);
            let far = edges_x.iter().all(|e| (x - e).abs() * nx as f64 > 4.0)
                && edges_y.iter().all(|e| (y - e).abs() * ny as f64 > 4.0);
            if far {
                let p = &v[(r * nx + cl) * 4..(r * nx + cl) * 4 + 3];
                assert!(p.iter().all(|&q| q < 1e-3 * peak), "pixel ({r}, {cl}) away from every edge is drawn: {p:?}");
                dark += 1;
            }
        }
    }
    assert!(dark > 100, "only {dark} pixels checked dark");
}

#[test]
fn a_box_behind_opaque_gas_is_hidden_and_one_in_front_shows() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("slab.h5");
    // An opaque black slab, 0.4 < z < 0.6, across the whole domain.
    box_file(&data, [0.0; 3], [1.0; 3], 40, &|_, _, z| if (0.4..0.6).contains(&z) { 1000.0 } else { 0.0 });
    let (c, n, north, w, nx) = (DVec3::splat(0.5), DVec3::new(0.25, 0.15, -1.0), DVec3::Y, (1.6, 1.6), 160usize);
    let view = [
        "--center",
        "0.5,0.5,0.5",
        "--normal",
        "0.25,0.15,-1",
        "--north",
        "0,1,0",
        "--width",
        "1.6",
        "--depth",
        "3",
        "--resolution",
        "160",
        "--linear",
        "--bounds",
        "1,2000",
        "--no-ghost",
    ];
    // The line's own contribution at the pixel of point p, channel ch:
    // with lines minus without.
    let at = |with: &[f64], without: &[f64], p: DVec3, ch: usize| {
        let (cc, rr) = pixel(p, c, n, north, w, nx, nx);
        let mut m = 0.0f64;
        for r in (rr.round() as usize).saturating_sub(1)..=(rr.round() as usize + 1) {
            for cl in (cc.round() as usize).saturating_sub(1)..=(cc.round() as usize + 1) {
                let i = (r * nx + cl) * 4 + ch;
                m = m.max(with[i] - without[i]);
            }
        }
        m
    };
    // Grey: a black opaque slab. Per channel: a red slab, which absorbs
    // red only (absorption = emission per channel, yt's model): a white
    // line behind it loses its red and keeps its green.
    for (grey, tf, hidden, kept) in [
        (true, "gaussian x=1000 w=1e7 rgba=0/0/0/100", 0usize, None),
        (false, "gaussian x=1000 w=1e7 rgba=1/0/0/100", 0, Some(1usize)),
    ] {
        let mut args = vec!["render", data.to_str().unwrap(), "--tf", tf];
        args.extend(view);
        if grey {
            args.push("--grey-opacity");
        }
        let (_, _, without) = raw(&args, 0);
        args.push("--draw-domain");
        let (_, _, v) = raw(&args, 0);
        let k = 1.0; // lines are drawn at the display scale of the gas (1 here, or the fallback 1)
                     // Mid-edges of the top square (z = 1, in front of the slab for an
                     // eye above) show. Of the bottom square (z = 0), the edges at y = 1
                     // and x = 1 are seen through the slab and are hidden; those at
                     // y = 0 and x = 0 are seen from outside the domain (the view is
                     // oblique), past the slab's side, and show.
        let show = kept.unwrap_or(0);
        for (x, y) in [(0.5, 0.0), (0.5, 1.0), (0.0, 0.5), (1.0, 0.5)] {
            let front = at(&v, &without, DVec3::new(x, y, 1.0), show);
            assert!(front > 0.5 * k, "grey {grey}: the edge in front at ({x}, {y}, 1) adds {front}");
        }
        for (x, y) in [(0.5, 1.0), (1.0, 0.5)] {
            let back = at(&v, &without, DVec3::new(x, y, 0.0), hidden);
            assert!(
                back < 1e-3 * k,
                "grey {grey}: the edge behind the slab at ({x}, {y}, 0) adds {back} in channel {hidden}"
            );
            if let Some(ch) = kept {
                let through = at(&v, &without, DVec3::new(x, y, 0.0), ch);
                assert!(through > 0.5 * k, "channel {ch} of the edge at ({x}, {y}, 0) passes the red slab: {through}");
            }
        }
        for (x, y) in [(0.5, 0.0), (0.0, 0.5)] {
            let side = at(&v, &without, DVec3::new(x, y, 0.0), show);
            assert!(side > 0.5 * k, "grey {grey}: the edge at ({x}, {y}, 0), seen past the slab, adds {side}");
        }
        // A vertical edge: above the slab it shows, below it does not.
        assert!(at(&v, &without, DVec3::new(1.0, 1.0, 0.85), show) > 0.5 * k, "grey {grey}");
        assert!(at(&v, &without, DVec3::new(1.0, 1.0, 0.15), hidden) < 1e-3 * k, "grey {grey}");
    }
}

#[test]
fn annotated_renders_are_the_same_for_one_and_three_ranks() {
    let Some(data) = shared_path("reference/data/amr3.h5") else { return };
    for lens in ["plane-parallel", "perspective"] {
        let args = [
            "render",
            data.to_str().unwrap(),
            "--resolution",
            "64",
            "--grey-opacity",
            "--draw-grids",
            "--draw-domain",
            "--draw-axes",
            "--normal",
            "1,0.6,0.4",
            "--lens",
            lens,
        ];
        let (w1, h1, one) = raw(&args, 0);
        let (w3, h3, three) = raw(&args, 3);
        assert_same_image(&format!("{lens}: P=3 against one process"), &[h3, w3, 4], &three, &[h1, w1, 4], &one, 1e-6);
    }
}

#[test]
fn the_colorbar_shows_the_transfer_function_on_the_png_only() {
    let dir = tempfile::tempdir().unwrap();
    let (a_png, a_raw) = (dir.path().join("a.png"), dir.path().join("a.npy"));
    let (b_png, b_raw) = (dir.path().join("b.png"), dir.path().join("b.npy"));
    let base =
        ["render", "demo", "--resolution", "320x240", "--bounds", "-3,2", "--log", "--tf", "layers n=5 cmap=viridis"];
    let mut a = base.to_vec();
    a.extend(["-o", a_png.to_str().unwrap(), "--raw", a_raw.to_str().unwrap()]);
    let mut b = base.to_vec();
    b.extend(["-o", b_png.to_str().unwrap(), "--raw", b_raw.to_str().unwrap(), "--colorbar"]);
    for args in [a, b] {
        let r = run_bounded(brickcast_cmd(0, &args), 120.0);
        assert_eq!(r.code, Some(0), "{}", r.stderr);
    }
    assert_eq!(std::fs::read(&a_raw).unwrap(), std::fs::read(&b_raw).unwrap(), "--raw keeps the rendered values");
    let pa = image::open(&a_png).unwrap().to_rgb8();
    let pb = image::open(&b_png).unwrap().to_rgb8();
    let (w, h) = pa.dimensions();
    // The bar: 6 px (w/40 = 8) wide, 60% of the height, left of 6 label
    // characters; pixels changed only in the right part of the image.
    let changed: Vec<(u32, u32)> = (0..h)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .filter(|&(x, y)| pa.get_pixel(x, y) != pb.get_pixel(x, y))
        .collect();
    assert!(changed.len() > 500, "the colorbar is drawn: {} pixels", changed.len());
    // Changes: the bar and its labels on the right, and the title line
    // just above the bar.
    let (bar_top, x0) = ((h - h * 6 / 10) / 2, w - 6 - 48 - w / 40);
    assert!(
        changed.iter().all(|&(x, y)| x + 1 >= x0 || (y + 14 >= bar_top && y < bar_top)),
        "only the bar, its labels and its title change"
    );
    // Along the bar's centre column, bottom to top, the colour tables of
    // the transfer function (black between the layers), through the PNG's
    // display mapping like every pixel of the image.
    let tf = {
        let mut t = brickcast::transfer::parse_spec("layers n=5 cmap=viridis", (-3.0, 2.0), false).unwrap();
        t.grey_opacity = false;
        t
    };
    let x1 = w as usize - 6 - 48;
    let x = (x1 - 4) as u32;
    let (bar_h, y0) = (h as usize * 6 / 10, (h as usize - h as usize * 6 / 10) / 2);
    let mut checked = 0;
    for yy in (2..bar_h - 2).step_by(3) {
        let t = 1.0 - (yy as f64 + 0.5) / bar_h as f64;
        let v = -3.0 + 5.0 * t;
        // Shown as the image's own colours are (the PNG's hue-true display).
        let rgb = [0, 1, 2].map(|c| tf.eval_table(c, v).clamp(0.0, 1.0));
        let want = brickcast::output::Display::Hue.map(rgb).map(|x| (x * 255.0) as i32);
        let got = pb.get_pixel(x, (y0 + yy) as u32).0.map(|c| c as i32);
        for c in 0..3 {
            assert!((got[c] - want[c]).abs() <= 2, "bar at {v:.3}: {got:?}, table {want:?}");
        }
        checked += 1;
    }
    assert!(checked > 40);
}
