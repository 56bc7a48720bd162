//! Every output's metadata: the scene (as a scene file), the dataset and
//! field, brickcast's version and git revision, ranks x threads and the
//! phase timings. Written into PNG text chunks (`tEXt`, key `brickcast`)
//! and, with `--metadata FILE.json`, a JSON sidecar whose `scene` entry
//! `--scene FILE.json` reads back (the run is reproduced).

use crate::error::{Error, Result};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// What a run records about itself.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Metadata {
    /// `render`, `movie`, `project`.
    pub command: String,
    /// The settings as a scene file (`--dump-scene`'s text), when the
    /// command has scenes.
    pub scene: Option<String>,
    /// `--metadata FILE.json`.
    pub sidecar: Option<PathBuf>,
}

/// brickcast's version and the git revision it was built from.
pub fn version() -> String {
    format!("{} ({})", env!("CARGO_PKG_VERSION"), env!("BRICKCAST_GIT_REV"))
}

/// The record of one run as JSON.
#[allow(clippy::too_many_arguments)]
pub fn record(
    m: &Metadata,
    dataset: &str,
    field: &str,
    ranks: usize,
    threads: usize,
    phases: &[(&str, f64)],
    outputs: &[PathBuf],
) -> serde_json::Value {
    let mut timings = serde_json::Map::new();
    for (k, v) in phases {
        let e = timings.entry(k.to_string()).or_insert(serde_json::json!(0.0));
        *e = serde_json::json!(e.as_f64().unwrap_or(0.0) + v);
    }
    serde_json::json!({
        "software": "brickcast",
        "version": env!("CARGO_PKG_VERSION"),
        "git_revision": env!("BRICKCAST_GIT_REV"),
        "command": m.command,
        "dataset": dataset,
        "field": field,
        "ranks": ranks,
        "threads_per_rank": threads,
        "timings_s": timings,
        "outputs": outputs.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "scene": m.scene,
    })
}

/// Put `rec` into the PNG files `pngs` (text chunks `Software` and
/// `brickcast`) and, pretty-printed, into the sidecar file.
pub fn emit(rec: &serde_json::Value, pngs: &[&Path], sidecar: Option<&Path>) -> Result<()> {
    let text = rec.to_string();
    let software = format!("brickcast {}", version());
    for p in pngs {
        append_png_text(p, &[("Software", &software), ("brickcast", &text)])?;
    }
    if let Some(t) = sidecar {
        let pretty = serde_json::to_string_pretty(rec).unwrap_or(text);
        std::fs::write(t, pretty + "\n").map_err(|e| Error::Io { path: t.to_path_buf(), message: e.to_string() })?;
    }
    Ok(())
}

/// Append `tEXt` chunks before the `IEND` of the PNG file `path` (an
/// append: the image data is not rewritten, however large).
pub fn append_png_text(path: &Path, entries: &[(&str, &str)]) -> Result<()> {
    let io = |e: std::io::Error| Error::Io { path: path.to_path_buf(), message: format!("PNG text chunk: {e}") };
    let mut f = std::fs::OpenOptions::new().read(true).write(true).open(path).map_err(io)?;
    let len = f.metadata().map_err(io)?.len();
    if len < 20 {
        return Err(Error::Io { path: path.to_path_buf(), message: "not a PNG file".into() });
    }
    let mut tail = [0u8; 12];
    f.seek(SeekFrom::Start(len - 12)).map_err(io)?;
    f.read_exact(&mut tail).map_err(io)?;
    if &tail[4..8] != b"IEND" {
        return Err(Error::Io { path: path.to_path_buf(), message: "PNG file does not end in IEND".into() });
    }
    f.seek(SeekFrom::Start(len - 12)).map_err(io)?;
    let mut out = Vec::new();
    for (k, v) in entries {
        // tEXt: Latin-1 keyword (1-79 bytes), a NUL, Latin-1 text (our JSON is ASCII-escaped).
        let text = v
            .chars()
            .map(|c| if c.is_ascii() { c.to_string() } else { format!("\\u{:04x}", c as u32) })
            .collect::<String>();
        let mut data = Vec::with_capacity(k.len() + 1 + text.len());
        data.extend_from_slice(k.as_bytes());
        data.push(0);
        data.extend_from_slice(text.as_bytes());
        out.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let mut crc = crc32fast::Hasher::new();
        crc.update(b"tEXt");
        crc.update(&data);
        out.extend_from_slice(b"tEXt");
        out.extend_from_slice(&data);
        out.extend_from_slice(&crc.finalize().to_be_bytes());
    }
    out.extend_from_slice(&tail);
    f.write_all(&out).map_err(io)?;
    f.sync_data().map_err(io)
}

/// The `tEXt` chunks of a PNG file (key, text).
pub fn read_png_text(path: &Path) -> Result<Vec<(String, String)>> {
    let bytes = std::fs::read(path).map_err(|e| Error::Io { path: path.to_path_buf(), message: e.to_string() })?;
    let mut out = Vec::new();
    let mut at = 8;
    while at + 12 <= bytes.len() {
        let n = u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap()) as usize;
        let kind = &bytes[at + 4..at + 8];
        if at + 12 + n > bytes.len() {
            break;
        }
        if kind == b"tEXt" {
            let data = &bytes[at + 8..at + 8 + n];
            if let Some(z) = data.iter().position(|&b| b == 0) {
                out.push((
                    String::from_utf8_lossy(&data[..z]).into_owned(),
                    String::from_utf8_lossy(&data[z + 1..]).into_owned(),
                ));
            }
        }
        at += 12 + n;
    }
    Ok(out)
}

/// Write an RGBA image as an OpenEXR file of 32-bit float R, G, B, A (the
/// raw values, as `--raw` holds them; row 0 at the top).
pub fn write_exr_file(file: &Path, dest: &Path, img: &crate::image::RgbaImage) -> Result<()> {
    let w = img.width;
    exr::prelude::write_rgba_file(file, img.width, img.height, |x, y| {
        let i = (y * w + x) * 4;
        (img.data[i], img.data[i + 1], img.data[i + 2], img.data[i + 3])
    })
    .map_err(|e| Error::Io { path: dest.to_path_buf(), message: format!("EXR: {e}") })
}

/// What a FITS projection's header records.
pub struct FitsHeaderOwned {
    pub field: String,
    pub weight: Option<String>,
    pub method: String,
    pub units: String,
    pub center: [f64; 3],
    pub normal: [f64; 3],
    pub north: [f64; 3],
    /// Image width (horizontal, vertical) and depth, code length.
    pub width: (f64, f64),
    pub depth: f64,
    pub dataset: String,
}

/// Write a projection as a FITS file: a float64 image, NAXIS1 = columns,
/// row 1 at the bottom (FITS's convention; `--raw` has row 0 at the top),
/// with the field, units, method, view and a linear WCS in code length
/// about the centre in the header.
pub fn write_fits_file(file: &Path, dest: &Path, img: &crate::image::ScalarImage, h: &FitsHeaderOwned) -> Result<()> {
    let (nx, ny) = (img.width, img.height);
    write_fits_with(file, dest, nx, ny, h, &mut |f, hdu, bad| {
        let mut flipped: Vec<f64> = Vec::with_capacity(nx * ny);
        for r in (0..ny).rev() {
            flipped.extend_from_slice(&img.data[r * nx..(r + 1) * nx]);
        }
        hdu.write_image(f, &flipped).map_err(bad)
    })
}

/// [`write_fits_file`] from rows read `strip` at a time (`rows(r0, n)`
/// gives rows `r0..r0 + n`, top first): the image is never held.
pub fn write_fits_streamed(
    file: &Path,
    dest: &Path,
    nx: usize,
    ny: usize,
    strip: usize,
    rows: &dyn Fn(usize, usize) -> Result<Vec<f64>>,
    h: &FitsHeaderOwned,
) -> Result<()> {
    let mut failed: Option<Error> = None;
    let r = write_fits_with(file, dest, nx, ny, h, &mut |f, hdu, bad| {
        let mut r0 = 0;
        while r0 < ny {
            let n = strip.max(1).min(ny - r0);
            let v = match rows(r0, n) {
                Ok(v) => v,
                Err(e) => {
                    failed = Some(e);
                    return Ok(());
                }
            };
            for k in 0..n {
                let r = r0 + k;
                let fr = ny - 1 - r; // FITS row index (0 = bottom)
                hdu.write_section(f, fr * nx, (fr + 1) * nx, &v[k * nx..(k + 1) * nx]).map_err(bad)?;
            }
            r0 += n;
        }
        Ok(())
    });
    match failed {
        Some(e) => Err(e),
        None => r,
    }
}

type Bad<'a> = &'a dyn Fn(fitsio::errors::Error) -> Error;

fn write_fits_with(
    file: &Path,
    dest: &Path,
    nx: usize,
    ny: usize,
    h: &FitsHeaderOwned,
    data: &mut dyn FnMut(&mut fitsio::FitsFile, &fitsio::hdu::FitsHdu, Bad) -> Result<()>,
) -> Result<()> {
    use fitsio::images::{ImageDescription, ImageType};
    let bad = |e: fitsio::errors::Error| Error::Io { path: dest.to_path_buf(), message: format!("FITS: {e}") };
    let desc = ImageDescription { data_type: ImageType::Double, dimensions: &[ny, nx] };
    let mut f = fitsio::FitsFile::create(file).with_custom_primary(&desc).open().map_err(bad)?;
    let hdu = f.primary_hdu().map_err(bad)?;
    data(&mut f, &hdu, &bad)?;
    let s = |k: &str, v: &str, f: &mut fitsio::FitsFile| hdu.write_key(f, k, (v.to_string(), "")).map_err(bad);
    s("ORIGIN", "brickcast", &mut f)?;
    s("BCVERS", &version(), &mut f)?;
    s("DATASET", &h.dataset, &mut f)?;
    s("FIELD", &h.field, &mut f)?;
    s("WEIGHT", h.weight.as_deref().unwrap_or("none"), &mut f)?;
    s("METHOD", &h.method, &mut f)?;
    s("BUNIT", &h.units, &mut f)?;
    let num = |k: &str, v: f64, f: &mut fitsio::FitsFile| hdu.write_key(f, k, v).map_err(bad);
    for (a, axis) in ["X", "Y", "Z"].iter().enumerate() {
        num(&format!("CENTER{axis}"), h.center[a], &mut f)?;
        num(&format!("NORMAL{axis}"), h.normal[a], &mut f)?;
        num(&format!("NORTH{axis}"), h.north[a], &mut f)?;
    }
    num("WIDTHX", h.width.0, &mut f)?;
    num("WIDTHY", h.width.1, &mut f)?;
    num("DEPTH", h.depth, &mut f)?;
    // Linear WCS on the image plane: offsets from the centre, code length.
    s("CTYPE1", "LINEAR", &mut f)?;
    s("CTYPE2", "LINEAR", &mut f)?;
    num("CRPIX1", (nx as f64 + 1.0) / 2.0, &mut f)?;
    num("CRPIX2", (ny as f64 + 1.0) / 2.0, &mut f)?;
    num("CRVAL1", 0.0, &mut f)?;
    num("CRVAL2", 0.0, &mut f)?;
    num("CDELT1", h.width.0 / nx as f64, &mut f)?;
    num("CDELT2", h.width.1 / ny as f64, &mut f)?;
    Ok(())
}
