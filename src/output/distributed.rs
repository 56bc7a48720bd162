//! Writing an image that no rank holds whole: after tiled compositing each
//! rank owns row bands of every tile (about 1/P of the image).
//!
//! * Raw `.npy`: rank 0 creates the file (header, full length) under a
//!   temporary name; every rank writes its own pixels at their offsets
//!   (positioned writes into one shared file); rank 0 renames it into place
//!   when all ranks are done. No rank ever holds more than its share.
//! * PNG: one strip of tile height at a time, each rank sends its pixels of
//!   the strip already quantised (3 or 6 bytes a pixel) to rank 0, which
//!   streams the rows into the encoder. Rank 0 holds one strip.
//! * The display scale (yt's max, or mean + S std) is reduced over ranks.

use crate::camera::PixelRect;
use crate::comm::{Comm, ReduceOp};
use crate::error::{Error, Result};
use crate::image::PartialImage;
use std::path::Path;

/// A rank's share: its pieces of every tile (full-image coordinates).
pub struct Share<'a> {
    pub pieces: &'a [PartialImage],
    pub width: usize,
    pub height: usize,
    pub grey: bool,
}

impl Share<'_> {
    fn alpha(&self, t: f32) -> f32 {
        if self.grey {
            1.0 - t
        } else {
            1.0
        }
    }

    /// The display scale over all ranks (see [`crate::output::display_scale`]).
    pub fn display_scale(&self, comm: &dyn Comm, sigma_clip: Option<f64>) -> Result<f64> {
        Ok(self.display_scales(comm, sigma_clip, false)?[0])
    }

    /// [`Share::display_scale`] of each channel on its own when
    /// `per_channel` (else the one scale, three times).
    pub fn display_scales(&self, comm: &dyn Comm, sigma_clip: Option<f64>, per_channel: bool) -> Result<[f64; 3]> {
        // Per group (a channel, or all three): max, n, sum, sum of squares.
        let groups = if per_channel { 3 } else { 1 };
        let (mut mx, mut st) = (vec![0.0f64; groups], vec![0.0f64; 3 * groups]);
        for p in self.pieces {
            for px in &p.pixels {
                let a = self.alpha(px.t[0]);
                for ch in 0..3 {
                    let g = if per_channel { ch } else { 0 };
                    let v = (px.c[ch] * a) as f64;
                    mx[g] = mx[g].max(v);
                    if v > 0.0 {
                        st[3 * g] += 1.0;
                        st[3 * g + 1] += v;
                        st[3 * g + 2] += v * v;
                    }
                }
            }
        }
        comm.allreduce(&mut mx, ReduceOp::Max)?;
        comm.allreduce(&mut st, ReduceOp::Sum)?;
        let scale = |g: usize| match sigma_clip {
            None => mx[g],
            Some(k) => {
                if st[3 * g] == 0.0 {
                    0.0
                } else {
                    let mean = st[3 * g + 1] / st[3 * g];
                    let var = (st[3 * g + 2] / st[3 * g] - mean * mean).max(0.0);
                    mean + k * var.sqrt()
                }
            }
        };
        Ok(std::array::from_fn(|c| scale(if per_channel { c } else { 0 })))
    }
}

const NPY_HEADER: usize = 128;

fn npy_header(h: usize, w: usize) -> Vec<u8> {
    let dict = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({h}, {w}, 4), }}");
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    let len = NPY_HEADER - 10;
    out.extend_from_slice(&(len as u16).to_le_bytes());
    let mut d = dict.into_bytes();
    while d.len() < len - 1 {
        d.push(b' ');
    }
    d.push(b'\n');
    out.extend_from_slice(&d);
    out
}

/// Every rank writes its pixels of a float32 `[H][W][4]` `.npy` in parallel
/// into `file` (the run's agreed temporary name; `path` names the
/// destination in messages). The caller renames it into place.
pub fn write_rgba_npy(comm: &dyn Comm, file: &Path, path: &Path, share: &Share) -> Result<()> {
    use std::os::unix::fs::FileExt;
    let tmp = file.to_path_buf();
    let io = |e: std::io::Error| Error::Io { path: path.to_path_buf(), message: e.to_string() };
    let mut ok = [1.0];
    let mut create_err = None;
    if comm.rank() == 0 {
        let r = (|| -> std::io::Result<()> {
            let f = crate::output::plan::temps::create(&tmp)?;
            f.write_all_at(&npy_header(share.height, share.width), 0)?;
            f.set_len((NPY_HEADER + share.height * share.width * 16) as u64)?;
            Ok(())
        })();
        if let Err(e) = r {
            ok[0] = 0.0;
            create_err = Some(e);
        }
    }
    comm.allreduce(&mut ok, ReduceOp::Min)?;
    if ok[0] == 0.0 {
        let why = create_err.map(|e| e.to_string()).unwrap_or_else(|| "rank 0 could not create it".into());
        return Err(Error::Io { path: path.to_path_buf(), message: format!("cannot create the output file: {why}") });
    }
    let result = (|| -> std::io::Result<()> {
        let f = std::fs::OpenOptions::new().write(true).open(&tmp)?;
        let mut row_buf: Vec<f32> = Vec::new();
        for p in share.pieces {
            for r in 0..p.rect.h {
                row_buf.clear();
                for px in &p.pixels[r * p.rect.w..(r + 1) * p.rect.w] {
                    row_buf.extend_from_slice(&[px.c[0], px.c[1], px.c[2], share.alpha(px.t[0])]);
                }
                let off = NPY_HEADER + ((p.rect.y0 + r) * share.width + p.rect.x0) * 16;
                f.write_all_at(bytemuck::cast_slice(&row_buf), off as u64)?;
            }
        }
        f.sync_data()
    })();
    let mut ok = [if result.is_ok() { 1.0 } else { 0.0 }];
    comm.allreduce(&mut ok, ReduceOp::Min)?;
    if ok[0] == 0.0 {
        if comm.rank() == 0 {
            let _ = std::fs::remove_file(&tmp);
        }
        return Err(result.err().map(io).unwrap_or_else(|| Error::Io {
            path: path.to_path_buf(),
            message: "another rank failed to write its part".into(),
        }));
    }
    Ok(())
}

const TAG_STRIP: u32 = 0x500;

/// Stream a PNG to rank 0 one strip (rows `strip_h` high) at a time; rank 0
/// writes `file` (the caller renames it into place).
#[allow(clippy::too_many_arguments)]
pub fn write_png(
    comm: &dyn Comm,
    file: &Path,
    path: &Path,
    share: &Share,
    scales: [f64; 3],
    bits16: bool,
    display: super::Display,
    strip_h: usize,
) -> Result<()> {
    let inv = scales.map(|s| if s > 0.0 { 1.0 / s } else { 0.0 });
    let bpp = if bits16 { 6 } else { 3 };
    let (w, h) = (share.width, share.height);
    let quant = |x: f64| -> [u8; 2] {
        if bits16 {
            ((x * 65535.0).round() as u16).to_be_bytes()
        } else {
            [(x * 255.0) as u8, 0]
        }
    };
    // Per strip: (rect, bytes) of each of this rank's pieces inside it.
    let encode_strip = |y0: usize, y1: usize| -> Vec<u8> {
        let mut out = Vec::new();
        let strip = PixelRect { x0: 0, y0, w, h: y1 - y0 };
        for p in share.pieces {
            let r = p.rect.intersect(&strip);
            if r.is_empty() {
                continue;
            }
            for v in [r.x0, r.y0, r.w, r.h] {
                out.extend_from_slice(&(v as u64).to_le_bytes());
            }
            for row in r.y0..r.y0 + r.h {
                for col in r.x0..r.x0 + r.w {
                    let px = p.pixels[(row - p.rect.y0) * p.rect.w + (col - p.rect.x0)];
                    let a = share.alpha(px.t[0]);
                    let rgb = display.map([0, 1, 2].map(|ch| (px.c[ch] * a) as f64 * inv[ch]));
                    for x in rgb {
                        let q = quant(x);
                        out.extend_from_slice(&q[..bpp / 3]);
                    }
                }
            }
        }
        out
    };
    let strips: Vec<(usize, usize)> = (0..h).step_by(strip_h.max(1)).map(|y| (y, (y + strip_h).min(h))).collect();
    if comm.rank() != 0 {
        for &(y0, y1) in &strips {
            comm.send(0, TAG_STRIP, &encode_strip(y0, y1))?;
        }
        return Ok(());
    }
    let tmp = file;
    {
        let err = |e: String| Error::Io { path: path.to_path_buf(), message: e };
        let mut f = std::io::BufWriter::new(crate::output::plan::temps::create(tmp).map_err(|e| err(e.to_string()))?);
        let mut enc = png::Encoder::new(&mut f, w as u32, h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(if bits16 { png::BitDepth::Sixteen } else { png::BitDepth::Eight });
        let mut writer = enc.write_header().map_err(|e| err(e.to_string()))?;
        let mut stream = writer.stream_writer().map_err(|e| err(e.to_string()))?;
        for &(y0, y1) in &strips {
            let mut strip = vec![0u8; (y1 - y0) * w * bpp];
            let mut place = |bytes: &[u8]| {
                let mut i = 0;
                while i < bytes.len() {
                    let u = |k: usize| u64::from_le_bytes(bytes[i + 8 * k..i + 8 * k + 8].try_into().unwrap()) as usize;
                    let (x0, ry0, rw, rh) = (u(0), u(1), u(2), u(3));
                    i += 32;
                    for row in 0..rh {
                        let dst = ((ry0 + row - y0) * w + x0) * bpp;
                        strip[dst..dst + rw * bpp].copy_from_slice(&bytes[i..i + rw * bpp]);
                        i += rw * bpp;
                    }
                }
            };
            place(&encode_strip(y0, y1));
            for r in 1..comm.size() {
                place(&comm.recv(r, TAG_STRIP)?);
            }
            use std::io::Write;
            stream.write_all(&strip).map_err(|e| err(e.to_string()))?;
        }
        stream.finish().map_err(|e| err(e.to_string()))?;
        drop(writer);
        // The last flush's error counts (a dropped buffer would lose it).
        use std::io::Write;
        f.flush().map_err(|e| err(e.to_string()))?;
        f.get_ref().sync_data().map_err(|e| err(e.to_string()))?;
        Ok(())
    }
}
