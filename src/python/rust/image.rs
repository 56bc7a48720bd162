//! Image helpers of the seed API: yt's 8-bit PNG bytes written the way
//! every brickcast output is (validated path, temporary file, rename), and
//! yt's line drawing (`lines`: a Bresenham walk blending one RGBA colour
//! per segment into an `[x][y][4]` float image).

use crate::errors::{invalid, IntoPy};
use numpy::{PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyReadwriteArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;
use std::path::Path;

/// Write `rgba` (`(height, width, 4)` bytes) as an 8-bit RGBA PNG at
/// `path`: it appears only complete, and its directory must exist.
#[pyfunction]
pub fn write_png8(py: Python<'_>, path: &str, rgba: PyReadonlyArray3<'_, u8>) -> PyResult<()> {
    let shape = rgba.shape().to_vec();
    if shape[2] != 4 {
        return Err(invalid(format!("write_png8 {path}: needs (height, width, 4) bytes, got {shape:?}")));
    }
    let (h, w) = (shape[0], shape[1]);
    let data = rgba.as_array().iter().copied().collect::<Vec<u8>>();
    let path = Path::new(path).to_path_buf();
    py.detach(move || {
        brickcast::output::write_atomically(&path, |tmp| {
            let img = image::RgbaImage::from_raw(w as u32, h as u32, data)
                .ok_or_else(|| brickcast::Error::invalid("image size does not match its data"))?;
            img.save_with_format(tmp, image::ImageFormat::Png)
                .map_err(|e| brickcast::Error::Io { path: path.clone(), message: e.to_string() })
        })
    })
    .py_err()
}

/// yt's `lines(image, xs, ys, colors, points_per_color, thick, flip)`:
/// for each pair of points `(xs[2k], ys[2k])`-`(xs[2k+1], ys[2k+1])`, walk
/// the Bresenham line and blend `colors[k / points_per_color]` (RGBA) into
/// the pixels at least `thick` from the border, `alpha' = a + A (1 - a)`,
/// `c' = ((1 - a) C alpha' + a c) / alpha'`; `flip` draws row `ny - y`.
/// Lines are walked into the image from outside and stop where they leave
/// it in their direction of motion.
#[pyfunction]
#[pyo3(signature = (image, xs, ys, colors, points_per_color=1, thick=1, flip=false))]
#[allow(clippy::too_many_arguments)]
pub fn draw_lines(
    mut image: PyReadwriteArray3<'_, f64>,
    xs: PyReadonlyArray1<'_, i64>,
    ys: PyReadonlyArray1<'_, i64>,
    colors: PyReadonlyArray2<'_, f64>,
    points_per_color: usize,
    thick: i64,
    flip: bool,
) -> PyResult<()> {
    let (xs, ys) = (xs.as_array(), ys.as_array());
    let colors = colors.as_array();
    if xs.len() != ys.len() || xs.len() % 2 != 0 {
        return Err(invalid(format!("draw_lines: {} x and {} y values (pairs needed)", xs.len(), ys.len())));
    }
    if colors.shape()[1] != 4 || points_per_color == 0 {
        return Err(invalid("draw_lines: colors must be (n, 4), points_per_color at least 1"));
    }
    if thick < 1 {
        // Row ny - y of a flipped line must stay inside the image.
        return Err(invalid(format!("draw_lines: thick {thick}: must be at least 1")));
    }
    let mut img = image.as_array_mut();
    let (nx, ny) = (img.shape()[0] as i64, img.shape()[1] as i64);
    if img.shape()[2] < 4 {
        return Err(invalid("draw_lines: the image needs 4 channels"));
    }
    for j in (0..xs.len()).step_by(2) {
        let k = j / points_per_color;
        if k >= colors.shape()[0] {
            return Err(invalid(format!("draw_lines: no colour for segment {}", j / 2)));
        }
        let col = [colors[[k, 0]], colors[[k, 1]], colors[[k, 2]], colors[[k, 3]]];
        let (mut x0, mut y0, x1, y1) = (xs[j], ys[j], xs[j + 1], ys[j + 1]);
        let (dx, dy) = ((x1 - x0).abs(), (y1 - y0).abs());
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let mut err = dx - dy;
        loop {
            if (x0 < thick && sx == -1)
                || (x0 > nx - thick && sx == 1)
                || (y0 < thick && sy == -1)
                || (y0 > ny - thick && sy == 1)
            {
                break;
            }
            if x0 >= thick && x0 < nx - thick && y0 >= thick && y0 < ny - thick {
                let (x, y) = (x0 as usize, if flip { (ny - y0) as usize } else { y0 as usize });
                let a = col[3];
                let a_new = a + img[[x, y, 3]] * (1.0 - a);
                img[[x, y, 3]] = a_new;
                for c in 0..3 {
                    let inv = if a_new != 0.0 { 1.0 / a_new } else { 0.0 };
                    img[[x, y, c]] = ((1.0 - a) * img[[x, y, c]] * a_new + a * col[c]) * inv;
                }
            }
            if x0 == x1 && y0 == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 > -dy {
                err -= dy;
                x0 += sx;
            }
            if e2 < dx {
                err += dx;
                y0 += sy;
            }
        }
    }
    Ok(())
}

/// The `(height, width, 4)` float32 array as the library's image.
fn rgba_image(rgba: &PyReadonlyArray3<'_, f32>, what: &str) -> PyResult<brickcast::image::RgbaImage> {
    let shape = rgba.shape().to_vec();
    if shape[2] != 4 || shape[0] == 0 || shape[1] == 0 {
        return Err(invalid(format!("{what}: needs a (height, width, 4) image, got {shape:?}")));
    }
    let data = rgba.as_array().iter().copied().collect::<Vec<f32>>();
    Ok(brickcast::image::RgbaImage { width: shape[1], height: shape[0], data })
}

/// The exposure (display scale) `write_rgba` gives a render without a
/// `scale`: yt's max(rgb * alpha), or the sigma clip.
#[pyfunction]
#[pyo3(signature = (rgba, sigma_clip=None))]
pub fn display_scale(rgba: PyReadonlyArray3<'_, f32>, sigma_clip: Option<f64>) -> PyResult<f64> {
    let img = rgba_image(&rgba, "display_scale")?;
    Ok(brickcast::output::display_scale(&img, sigma_clip))
}

/// The exposure of each channel on its own (a projection transfer
/// function's render: each channel another field, in its own units).
#[pyfunction]
#[pyo3(signature = (rgba, sigma_clip=None))]
pub fn display_scales(rgba: PyReadonlyArray3<'_, f32>, sigma_clip: Option<f64>) -> PyResult<[f64; 3]> {
    let img = rgba_image(&rgba, "display_scales")?;
    Ok(brickcast::output::display_scales(&img, sigma_clip, true))
}

/// Write a render (`(height, width, 4)` float32, row 0 at the top) as
/// `brickcast render` writes it: `kind` "png" (opaque on black, scaled by
/// `scale` or else yt's max(rgb * alpha) or the sigma clip; 16-bit with
/// `bits16`; `display` "hue" keeps each colour's hue above the exposure,
/// "clip" clips each channel as yt does) or "exr" (the raw float values). The file appears only
/// complete; its directory must exist. `scales` (one per channel) replace
/// `scale`; `per_channel` measures each channel's exposure on its own (a
/// projection transfer function's render, as `brickcast render` does).
#[pyfunction]
#[pyo3(signature = (path, rgba, kind, sigma_clip=None, scale=None, bits16=false, display="hue", per_channel=false, scales=None))]
#[allow(clippy::too_many_arguments)]
pub fn write_rgba(
    py: Python<'_>,
    path: &str,
    rgba: PyReadonlyArray3<'_, f32>,
    kind: &str,
    sigma_clip: Option<f64>,
    scale: Option<f64>,
    bits16: bool,
    display: &str,
    per_channel: bool,
    scales: Option<[f64; 3]>,
) -> PyResult<()> {
    let display = match display {
        "hue" => brickcast::output::Display::Hue,
        "clip" => brickcast::output::Display::Clip,
        other => return Err(invalid(format!("display '{other}': hue (the default) or clip (each channel, as yt)"))),
    };
    let img = rgba_image(&rgba, path)?;
    let path = Path::new(path).to_path_buf();
    let kind = kind.to_string();
    py.detach(move || {
        brickcast::output::write_atomically(&path, |tmp| match kind.as_str() {
            "png" => match (scales, scale) {
                (Some(k), _) => brickcast::output::write_png_file_scales(tmp, &path, &img, k, bits16, display),
                (None, Some(s)) => brickcast::output::write_png_file_scaled(tmp, &path, &img, s, bits16, display),
                (None, None) if per_channel => {
                    let k = brickcast::output::display_scales(&img, sigma_clip, true);
                    brickcast::output::write_png_file_scales(tmp, &path, &img, k, bits16, display)
                }
                (None, None) => brickcast::output::write_png_file(tmp, &path, &img, sigma_clip, bits16, display),
            },
            "exr" => brickcast::output::metadata::write_exr_file(tmp, &path, &img),
            other => Err(brickcast::Error::invalid(format!("{}: unknown image kind '{other}'", path.display()))),
        })
    })
    .py_err()
}

/// Write a projection (`(height, width)` float64, row 0 at the top) as
/// `brickcast project` does: `kind` "fits" (float64, row 1 at the bottom,
/// the view and units in the header: `header` holds `field`, `weight`,
/// `method`, `units`, `center`, `normal`, `north`, `width`, `depth`,
/// `dataset`) or "png" (through `cmap`, log-scaled when the positive
/// values span over a decade).
#[pyfunction]
#[pyo3(signature = (path, values, kind, header=None, cmap="inferno"))]
pub fn write_values(
    py: Python<'_>,
    path: &str,
    values: PyReadonlyArray2<'_, f64>,
    kind: &str,
    header: Option<&Bound<'_, pyo3::types::PyDict>>,
    cmap: &str,
) -> PyResult<()> {
    let shape = values.shape().to_vec();
    if shape[0] == 0 || shape[1] == 0 {
        return Err(invalid(format!("{path}: an empty image")));
    }
    let img = brickcast::image::ScalarImage {
        width: shape[1],
        height: shape[0],
        data: values.as_array().iter().copied().collect(),
    };
    let get = |k: &str| -> PyResult<Option<Bound<'_, PyAny>>> {
        match header {
            Some(h) => h.get_item(k),
            None => Ok(None),
        }
    };
    let text = |k: &str, d: &str| -> PyResult<String> {
        Ok(match get(k)? {
            Some(v) if !v.is_none() => v.str()?.to_string(),
            _ => d.to_string(),
        })
    };
    let v3 = |k: &str| -> PyResult<[f64; 3]> {
        Ok(match get(k)? {
            Some(v) if !v.is_none() => v.extract()?,
            _ => [0.0; 3],
        })
    };
    let h = brickcast::output::metadata::FitsHeaderOwned {
        field: text("field", "")?,
        weight: match get("weight")? {
            Some(v) if !v.is_none() => Some(v.str()?.to_string()),
            _ => None,
        },
        method: text("method", "integrate")?,
        units: text("units", "")?,
        center: v3("center")?,
        normal: v3("normal")?,
        north: v3("north")?,
        width: match get("width")? {
            Some(v) if !v.is_none() => v.extract()?,
            _ => (0.0, 0.0),
        },
        depth: match get("depth")? {
            Some(v) if !v.is_none() => v.extract()?,
            _ => 0.0,
        },
        dataset: text("dataset", "")?,
    };
    let c = brickcast::transfer::Colormap::by_name(cmap).py_err()?;
    let path = Path::new(path).to_path_buf();
    let kind = kind.to_string();
    py.detach(move || {
        brickcast::output::write_atomically(&path, |tmp| match kind.as_str() {
            "fits" => brickcast::output::metadata::write_fits_file(tmp, &path, &img, &h),
            "png" => brickcast::output::write_scalar_png_file(tmp, &path, &img, &c),
            other => Err(brickcast::Error::invalid(format!("{}: unknown image kind '{other}'", path.display()))),
        })
    })
    .py_err()
}

/// Encode the PNG frames matching `pattern` (`frame_%04d.png`) into
/// `mp4` with ffmpeg (H.264, yuv420p), as `brickcast movie` does, within
/// `timeout` seconds, through a temporary file renamed into place. Returns
/// False (printing the ffmpeg command) when ffmpeg is not on the PATH.
#[pyfunction]
#[pyo3(signature = (pattern, mp4, fps=30.0, timeout=None))]
pub fn make_mp4(py: Python<'_>, pattern: &str, mp4: &str, fps: f64, timeout: Option<f64>) -> PyResult<bool> {
    if !(fps > 0.0 && fps <= 1000.0) {
        return Err(invalid(format!("fps {fps}: must be in (0, 1000]")));
    }
    let timeout = timeout.unwrap_or(600.0);
    if !(timeout > 0.0 && timeout <= 86400.0) {
        return Err(invalid(format!("timeout {timeout}: seconds in (0, 86400]")));
    }
    let limit = std::time::Duration::from_secs_f64(timeout);
    let (pattern, mp4) = (Path::new(pattern).to_path_buf(), Path::new(mp4).to_path_buf());
    py.detach(move || brickcast::output::mp4::make_mp4(&pattern, &mp4, fps, &[], limit, false)).py_err()
}
