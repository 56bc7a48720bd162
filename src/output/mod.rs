//! Output files: PNG (8 or 16 bit, normalised for display as yt does) and
//! raw float32 `.npy` arrays for science.
//!
//! Every file is written to a temporary name beside its destination and
//! renamed into place only when complete, so a failed run never leaves a
//! partial file where a good one was expected.

pub mod distributed;
pub mod metadata;
pub mod mp4;
pub mod plan;

use crate::error::{Error, Result};
use crate::image::{RgbaImage, ScalarImage};
use crate::transfer::Colormap;
use std::path::{Path, PathBuf};

/// Write via a temporary file in the same directory, then rename.
pub fn write_atomically(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    if !dir.is_dir() {
        return Err(Error::Io {
            path: path.to_path_buf(),
            message: format!("directory {} does not exist", dir.display()),
        });
    }
    let name = path.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_else(|| "out".into());
    let tmp: PathBuf = dir.join(format!(".{name}.partial-{}", std::process::id()));
    plan::temps::register(&tmp);
    let r = write(&tmp).and_then(|_| {
        std::fs::rename(&tmp, path).map_err(|e| Error::Io { path: path.to_path_buf(), message: e.to_string() })
    });
    if r.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    plan::temps::unregister(&tmp);
    r
}

/// Display scale of an RGBA render: yt's `max(rgb * alpha)`, or with a sigma
/// clip `mean + sigma * std` of the non-zero values.
pub fn display_scale(img: &RgbaImage, sigma_clip: Option<f64>) -> f64 {
    scale_of(img.data.chunks_exact(4).flat_map(|p| [p[0] * p[3], p[1] * p[3], p[2] * p[3]]), sigma_clip)
}

/// The display scale of `vals`: their maximum, or `mean + sigma * std` of
/// the positive ones.
fn scale_of(vals: impl Iterator<Item = f32>, sigma_clip: Option<f64>) -> f64 {
    match sigma_clip {
        None => vals.fold(0.0f64, |m, v| m.max(v as f64)),
        Some(s) => {
            let nz: Vec<f64> = vals.filter(|&v| v > 0.0).map(|v| v as f64).collect();
            if nz.is_empty() {
                return 0.0;
            }
            let mean = nz.iter().sum::<f64>() / nz.len() as f64;
            let var = nz.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / nz.len() as f64;
            mean + s * var.sqrt()
        }
    }
}

/// How a PNG shows colours brighter than its exposure (the display scale,
/// shown as full brightness). All three channels are always divided by the
/// same exposure.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Display {
    /// Hue-true (the default): a colour whose largest channel `m` (in
    /// units of the exposure) is above the knee `K = 0.8` is scaled as a
    /// whole by `f(m) / m`, with the shoulder
    /// `f(m) = K + (1 - K) (1 - exp(-(m - K) / (1 - K)))`: continuous with
    /// slope 1 at the knee, increasing towards 1 (which it reaches in floating
    /// point near m = 7.8). The channels keep their
    /// ratios, so hue and saturation are the render's; only brightness is
    /// compressed above `K`.
    #[default]
    Hue,
    /// Each channel clipped to [0, 1] on its own (yt's `write_png`): a
    /// bright colour drifts towards white or another hue.
    Clip,
}

/// The knee of [`Display::Hue`]'s shoulder.
pub const DISPLAY_KNEE: f64 = 0.8;

impl Display {
    /// The displayed colour in [0, 1] of `rgb` (already divided by the
    /// exposure). Negative and NaN channels show as 0.
    #[inline]
    pub fn map(self, rgb: [f64; 3]) -> [f64; 3] {
        // `x > 0.0` is false for NaN: such a channel shows as 0.
        let v = rgb.map(|x| if x > 0.0 { x } else { 0.0 });
        match self {
            Display::Clip => v.map(|x| x.min(1.0)),
            Display::Hue => {
                let m = v[0].max(v[1]).max(v[2]);
                if m <= DISPLAY_KNEE {
                    return v;
                }
                if !m.is_finite() {
                    return v.map(|x| if x.is_infinite() { 1.0 } else { 0.0 });
                }
                let k = DISPLAY_KNEE;
                let f = k + (1.0 - k) * (1.0 - (-(m - k) / (1.0 - k)).exp());
                let s = f / m;
                v.map(|x| (x * s).min(1.0))
            }
        }
    }
}

/// Write an RGBA render as an opaque RGB PNG on black (via a temporary file).
pub fn write_png(path: &Path, img: &RgbaImage, sigma_clip: Option<f64>, bits16: bool) -> Result<()> {
    write_atomically(path, |tmp| write_png_file(tmp, path, img, sigma_clip, bits16, Display::Hue))
}

/// [`write_png`] straight to `file` (`path` names the destination in messages).
pub fn write_png_file(
    file: &Path,
    path: &Path,
    img: &RgbaImage,
    sigma_clip: Option<f64>,
    bits16: bool,
    display: Display,
) -> Result<()> {
    write_png_file_scaled(file, path, img, display_scale(img, sigma_clip), bits16, display)
}

/// The displayed colour in [0, 1] of a pixel `p` (RGBA) at exposures `1 / inv`.
#[inline]
fn shown(p: &[f32], inv: [f64; 3], display: Display) -> [f64; 3] {
    display.map([0, 1, 2].map(|c| (p[c] * p[3]) as f64 * inv[c]))
}

/// [`display_scale`] of each channel on its own (`per_channel`: a
/// projection transfer function's channels integrate different fields),
/// or the one scale of all three.
pub fn display_scales(img: &RgbaImage, sigma_clip: Option<f64>, per_channel: bool) -> [f64; 3] {
    if !per_channel {
        return [display_scale(img, sigma_clip); 3];
    }
    std::array::from_fn(|c| scale_of(img.data.chunks_exact(4).map(|p| p[c] * p[3]), sigma_clip))
}

/// [`write_png_file`] with a given display scale (the value shown as full
/// brightness), e.g. the gas's scale when lines are drawn over it.
pub fn write_png_file_scaled(
    file: &Path,
    path: &Path,
    img: &RgbaImage,
    scale: f64,
    bits16: bool,
    display: Display,
) -> Result<()> {
    write_png_file_scales(file, path, img, [scale; 3], bits16, display)
}

/// [`write_png_file_scaled`] with a scale per channel.
pub fn write_png_file_scales(
    file: &Path,
    path: &Path,
    img: &RgbaImage,
    scales: [f64; 3],
    bits16: bool,
    display: Display,
) -> Result<()> {
    let inv = scales.map(|s| if s > 0.0 { 1.0 / s } else { 0.0 });
    let io = |e: image::ImageError| Error::Io { path: path.to_path_buf(), message: e.to_string() };
    let tmp = file;
    {
        let (w, h) = (img.width as u32, img.height as u32);
        if bits16 {
            let buf: Vec<u16> = img
                .data
                .chunks_exact(4)
                .flat_map(|p| shown(p, inv, display).map(|x| (x * 65535.0).round() as u16))
                .collect();
            let ib = image::ImageBuffer::<image::Rgb<u16>, _>::from_raw(w, h, buf).expect("buffer size");
            save_png(tmp, path, |w| ib.write_to(w, image::ImageFormat::Png).map_err(io))
        } else {
            let buf: Vec<u8> =
                img.data.chunks_exact(4).flat_map(|p| shown(p, inv, display).map(|x| (x * 255.0) as u8)).collect();
            let ib = image::ImageBuffer::<image::Rgb<u8>, _>::from_raw(w, h, buf).expect("buffer size");
            save_png(tmp, path, |w| ib.write_to(w, image::ImageFormat::Png).map_err(io))
        }
    }
}

/// Encode into `file` through a buffer whose final flush is checked (a
/// buffer flushed only when dropped loses the error of a full disk or a
/// file-size limit, and a truncated file would be renamed into place).
fn save_png(
    file: &Path,
    path: &Path,
    encode: impl FnOnce(&mut std::io::BufWriter<std::fs::File>) -> Result<()>,
) -> Result<()> {
    use std::io::Write;
    let io = |e: std::io::Error| Error::Io { path: path.to_path_buf(), message: e.to_string() };
    let mut w = std::io::BufWriter::new(plan::temps::create(file).map_err(io)?);
    encode(&mut w)?;
    w.flush().map_err(io)?;
    w.into_inner().map_err(|e| io(e.into_error()))?.sync_data().map_err(io)
}

/// Write a projection as a PNG through a colormap, log-scaled when all
/// positive values span more than a decade (via a temporary file).
pub fn write_scalar_png(path: &Path, img: &ScalarImage, cmap: &Colormap) -> Result<()> {
    write_atomically(path, |tmp| write_scalar_png_file(tmp, path, img, cmap))
}

/// [`write_scalar_png`] straight to `file`.
pub fn write_scalar_png_file(file: &Path, path: &Path, img: &ScalarImage, cmap: &Colormap) -> Result<()> {
    write_scalar_png_file_bar(file, path, img, cmap, None)
}

/// [`write_scalar_png_file`], with a colorbar titled `bar` when given
/// (labelled in the image's values, on the PNG's own log or linear scale).
pub fn write_scalar_png_file_bar(
    file: &Path,
    path: &Path,
    img: &ScalarImage,
    cmap: &Colormap,
    bar: Option<&str>,
) -> Result<()> {
    let pos: Vec<f64> = img.data.iter().copied().filter(|v| *v > 0.0 && v.is_finite()).collect();
    let (lo, hi) = pos.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, &v| (a.0.min(v), a.1.max(v)));
    let log = !pos.is_empty() && hi / lo > 10.0;
    let map = |v: f64| -> f64 {
        if !(v > 0.0) || pos.is_empty() {
            return 0.0;
        }
        if log {
            (v.log10() - lo.log10()) / (hi.log10() - lo.log10()).max(1e-300)
        } else {
            v / hi
        }
    };
    let io = |e: image::ImageError| Error::Io { path: path.to_path_buf(), message: e.to_string() };
    let tmp = file;
    {
        let mut rgb: Vec<[f64; 3]> = img.data.iter().map(|&v| cmap.rgb(map(v))).collect();
        if let (Some(title), false) = (bar, pos.is_empty()) {
            let mut over = RgbaImage {
                width: img.width,
                height: img.height,
                data: rgb.iter().flat_map(|c| [c[0] as f32, c[1] as f32, c[2] as f32, 1.0]).collect(),
            };
            let (blo, bhi) = if log { (lo, hi) } else { (0.0, hi) };
            crate::overlay::colormap_bar(&mut over, cmap, blo, bhi, log, title);
            rgb = over.data.chunks_exact(4).map(|p| [p[0] as f64, p[1] as f64, p[2] as f64]).collect();
        }
        let buf: Vec<u8> =
            rgb.iter().flat_map(|c| [(c[0] * 255.0) as u8, (c[1] * 255.0) as u8, (c[2] * 255.0) as u8]).collect();
        let ib = image::ImageBuffer::<image::Rgb<u8>, _>::from_raw(img.width as u32, img.height as u32, buf)
            .expect("buffer size");
        save_png(tmp, path, |w| ib.write_to(w, image::ImageFormat::Png).map_err(io))
    }
}

/// A projection's PNG from rows read `strip` at a time (`rows(r0, n)`, top
/// first), through `cmap` on the same scale as [`write_scalar_png_file`]
/// (log10 between the smallest positive value `lo` and the largest `hi` when
/// they span more than a decade, else linear to `hi`): the image is never held.
#[allow(clippy::too_many_arguments)]
pub fn write_scalar_png_streamed(
    file: &Path,
    path: &Path,
    nx: usize,
    ny: usize,
    strip: usize,
    rows: &dyn Fn(usize, usize) -> Result<Vec<f64>>,
    lo: f64,
    hi: f64,
    cmap: &Colormap,
) -> Result<()> {
    let any = lo.is_finite() && hi.is_finite() && hi > 0.0;
    let log = any && hi / lo > 10.0;
    let map = |v: f64| -> f64 {
        if !(v > 0.0) || !any {
            return 0.0;
        }
        if log {
            (v.log10() - lo.log10()) / (hi.log10() - lo.log10()).max(1e-300)
        } else {
            v / hi
        }
    };
    let io = |e: String| Error::Io { path: path.to_path_buf(), message: e };
    save_png(file, path, |w| {
        let mut enc = png::Encoder::new(w, nx as u32, ny as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().map_err(|e| io(e.to_string()))?;
        let mut sw = wr.stream_writer().map_err(|e| io(e.to_string()))?;
        use std::io::Write;
        let mut r0 = 0;
        while r0 < ny {
            let n = strip.max(1).min(ny - r0);
            let v = rows(r0, n)?;
            let buf: Vec<u8> = v
                .iter()
                .flat_map(|&x| {
                    let c = cmap.rgb(map(x));
                    [(c[0] * 255.0) as u8, (c[1] * 255.0) as u8, (c[2] * 255.0) as u8]
                })
                .collect();
            sw.write_all(&buf).map_err(|e| io(e.to_string()))?;
            r0 += n;
        }
        sw.finish().map_err(|e| io(e.to_string()))?;
        Ok(())
    })
}

fn write_npy<A: ndarray_npy::WritableElement, D: ndarray::Dimension>(
    file: &Path,
    path: &Path,
    arr: ndarray::ArrayView<A, D>,
) -> Result<()> {
    use ndarray_npy::WriteNpyExt;
    let io = |e: String| Error::Io { path: path.to_path_buf(), message: e };
    let f = plan::temps::create(file).map_err(|e| io(e.to_string()))?;
    let mut w = std::io::BufWriter::new(f);
    arr.write_npy(&mut w).map_err(|e| io(e.to_string()))?;
    use std::io::Write;
    w.flush().map_err(|e| io(e.to_string()))?;
    w.get_ref().sync_data().map_err(|e| io(e.to_string()))
}

/// Raw render: float32 `[H][W][4]` (RGBA, unnormalised, row 0 at the top), via a temporary file.
pub fn write_rgba_npy(path: &Path, img: &RgbaImage) -> Result<()> {
    write_atomically(path, |tmp| write_rgba_npy_file(tmp, path, img))
}

/// [`write_rgba_npy`] straight to `file`.
pub fn write_rgba_npy_file(file: &Path, path: &Path, img: &RgbaImage) -> Result<()> {
    let arr = ndarray::ArrayView3::from_shape((img.height, img.width, 4), &img.data).expect("shape");
    write_npy(file, path, arr)
}

/// Raw projection: float32 `[H][W]`, via a temporary file.
pub fn write_scalar_npy(path: &Path, img: &ScalarImage) -> Result<()> {
    write_atomically(path, |tmp| write_scalar_npy_file(tmp, path, img))
}

/// [`write_scalar_npy`] straight to `file`.
pub fn write_scalar_npy_file(file: &Path, path: &Path, img: &ScalarImage) -> Result<()> {
    let v: Vec<f32> = img.data.iter().map(|&x| x as f32).collect();
    let arr = ndarray::ArrayView2::from_shape((img.height, img.width), &v).expect("shape");
    write_npy(file, path, arr)
}

/// The header of a float32 C-order `.npy` of shape (rows, cols), version
/// 1.0, padded so the data start on a 64-byte boundary.
pub fn npy_f32_header(rows: usize, cols: usize) -> Vec<u8> {
    let dict = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({rows}, {cols}), }}");
    let unpadded = 10 + dict.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    let mut h = b"\x93NUMPY\x01\x00".to_vec();
    let hl = (dict.len() + pad + 1) as u16;
    h.extend_from_slice(&hl.to_le_bytes());
    h.extend_from_slice(dict.as_bytes());
    h.extend(std::iter::repeat_n(b' ', pad));
    h.push(b'\n');
    h
}

/// A projection's float32 `.npy` from float64 rows read `strip` at a time
/// (`rows(r0, n)`, top first): the image is never held.
pub fn write_scalar_npy_streamed(
    file: &Path,
    path: &Path,
    nx: usize,
    ny: usize,
    strip: usize,
    rows: &dyn Fn(usize, usize) -> Result<Vec<f64>>,
) -> Result<()> {
    use std::io::Write;
    let io = |e: std::io::Error| Error::Io { path: path.to_path_buf(), message: e.to_string() };
    let f = plan::temps::create(file).map_err(io)?;
    let mut w = std::io::BufWriter::new(f);
    w.write_all(&npy_f32_header(ny, nx)).map_err(io)?;
    let mut r0 = 0;
    while r0 < ny {
        let n = strip.max(1).min(ny - r0);
        let v = rows(r0, n)?;
        let r32: Vec<f32> = v.iter().map(|&x| x as f32).collect();
        w.write_all(bytemuck::cast_slice(&r32)).map_err(io)?;
        r0 += n;
    }
    w.flush().map_err(io)?;
    w.get_ref().sync_data().map_err(io)
}
