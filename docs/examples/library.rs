//! brickcast as a library: open the demo, prepare its scene once, then
//! render three transfer functions and two lenses from it, with no read
//! and no rebuild after the first preparation.
//!
//!     cargo run --release --example library -- OUT_DIR
//!
//! It writes six PNGs into OUT_DIR and prints, per render, the bytes the
//! render read (by the dataset's own count and by `/proc/self/io`).

use brickcast::comm::SingleComm;
use brickcast::scene::{FrameOptions, PrepareOptions, Scene};
use brickcast::settings::{CameraSettings, LensKind};
use brickcast::transfer::TransferFunction;
use brickcast::Dataset;
use std::sync::Arc;

fn main() -> brickcast::Result<()> {
    let out = std::path::PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| ".".into()));
    // Open: the hierarchy's metadata; no field data yet.
    let ds = Arc::new(Dataset::open("demo")?);
    println!("fields: {}", ds.fields().join(", "));
    // Prepare once: decompose over the ranks (one here), read this rank's
    // subtree and build its bricks of the density (log10 by default, as
    // it spans six decades).
    let comm = SingleComm;
    let scene = Scene::prepare(ds.clone(), &["density"], &comm, PrepareOptions::default())?;
    let e = scene.extrema("density")?;
    println!("density: {:e} .. {:e}; builds so far: {}", e.min, e.max, scene.telemetry().builds);
    // Three transfer functions...
    let tfs = [
        ("default", TransferFunction::default()),
        ("layers", TransferFunction::color("layers n=5 w=0.002 cmap=viridis")),
        ("colormap", TransferFunction::color("colormap lo=-2 hi=2 scale=0.5 cmap=plasma")),
    ];
    // ... and two lenses.
    let plane = CameraSettings { resolution: (256, 256), ..Default::default() };
    let persp = CameraSettings { lens: LensKind::Perspective, fov: Some(50.0), ..plane.clone() };
    let opts = FrameOptions::default();
    for (lens, settings) in [("plane", &plane), ("perspective", &persp)] {
        let cam = settings.resolve(&ds.hierarchy)?;
        for (name, tf) in &tfs {
            let rchar = brickcast::telemetry::os_bytes_read();
            let frame = scene.render(&cam, tf, &opts)?;
            let os = brickcast::telemetry::os_bytes_read() - rchar;
            let path = out.join(format!("library-{lens}-{name}.png"));
            brickcast::output::write_png(&path, frame.image().expect("rank 0 holds the image"), Some(4.0), false)?;
            println!(
                "{}: read {} bytes (dataset), {} bytes (OS, including this line's file writes' reads)",
                path.display(),
                frame.telemetry.bytes_read,
                os
            );
        }
    }
    println!("builds: {}", scene.telemetry().builds);
    Ok(())
}
