//! The wire formats of compositing: the 32-byte rect header, the forms a
//! chunk of pixels travels in (raw 24-byte pixels, grey 16-byte pixels, and
//! run-length encodings of either, told apart by length), and their
//! decoding into [`Span`]s of pixels. Every form gives the raw form's bits.

use super::view::blend_slices;
use super::Wire;
use crate::camera::PixelRect;
use crate::error::Result;
use crate::image::Pixel;

/// Bytes of a pixel on the wire in grey opacity: colour and one
/// transmittance.
pub(super) const GREY_BYTES: usize = 16;

/// The bytes to send for `px`: in grey (where every pixel's transmittances
/// are equal) 16-byte pixels, run-length encoded where shorter; otherwise
/// 24-byte pixels, run-length encoded where shorter (`wire.rle`). In grey
/// a chunk with unequal transmittances goes raw in 24 bytes a pixel (the
/// one form of that length).
pub(super) fn encode_chunk<'a>(
    px: &'a [Pixel],
    wire: Wire,
    enc: &'a mut Vec<u8>,
    grey: &'a mut Vec<[f32; 4]>,
) -> &'a [u8] {
    let equal = |p: &Pixel| {
        let t = p.t.map(f32::to_bits);
        t[0] == t[1] && t[1] == t[2]
    };
    if wire.grey && !px.is_empty() && px.iter().all(equal) {
        if wire.rle && encode_runs_of::<GREY_BYTES>(px, enc) {
            return enc;
        }
        grey.clear();
        grey.extend(px.iter().map(|p| [p.c[0], p.c[1], p.c[2], p.t[0]]));
        return bytemuck::cast_slice(grey);
    }
    if wire.rle && !wire.grey && encode_runs(px, enc) {
        return enc;
    }
    bytemuck::cast_slice(px)
}

/// A chunk as it arrived: its pixels (24 or 16 bytes each), or their runs
/// ([`encode_runs`]) and how many pixels they stand for.
pub(super) enum Chunk<'a> {
    Raw(&'a [Pixel]),
    Runs(&'a [u8], usize),
    Grey(&'a [u8]),
    GreyRuns(&'a [u8], usize),
}

/// The form of `b`, the bytes sent for `n` pixels, told by its length: 24
/// bytes a pixel is raw; in grey, 16 bytes a pixel is raw grey and anything
/// shorter grey runs; else anything shorter is runs. `b` must be aligned for
/// pixels.
pub(super) fn chunk_of(b: &[u8], n: usize, wire: Wire) -> Result<Chunk<'_>> {
    let px = std::mem::size_of::<Pixel>();
    Ok(if b.len() == n * px {
        Chunk::Raw(
            bytemuck::try_cast_slice(b)
                .map_err(|_| crate::error::Error::invalid("compositing: a chunk's pixels are not aligned"))?,
        )
    } else if b.len() > n * px {
        return Err(crate::error::Error::invalid(format!(
            "compositing: {} bytes for {n} pixels, more than their {} raw",
            b.len(),
            n * px
        )));
    } else if wire.grey && b.len() == n * GREY_BYTES {
        Chunk::Grey(b)
    } else if wire.grey {
        Chunk::GreyRuns(b, n)
    } else {
        Chunk::Runs(b, n)
    })
}

/// Pixels as they arrived: 24-byte pixels, or 16-byte grey ones (colour
/// and one transmittance).
#[derive(Clone, Copy)]
pub(super) enum Span<'a> {
    Px(&'a [Pixel]),
    Grey(&'a [[f32; 4]]),
}

impl<'a> Span<'a> {
    pub(super) fn len(&self) -> usize {
        match self {
            Span::Px(p) => p.len(),
            Span::Grey(g) => g.len(),
        }
    }
    pub(super) fn slice(&self, a: usize, b: usize) -> Span<'a> {
        match *self {
            Span::Px(p) => Span::Px(&p[a..b]),
            Span::Grey(g) => Span::Grey(&g[a..b]),
        }
    }
    /// Into `dst` (of the same length).
    pub(super) fn copy_to(&self, dst: &mut [Pixel]) {
        match *self {
            Span::Px(p) => dst.copy_from_slice(p),
            Span::Grey(g) => {
                for (d, g) in dst.iter_mut().zip(g) {
                    *d = Pixel { c: [g[0], g[1], g[2]], t: [g[3]; 3] };
                }
            }
        }
    }
    /// Blended into `dst` (of the same length): `dst` over it when
    /// `dst_in_front`, else it over `dst`.
    pub(super) fn blend_to(&self, dst: &mut [Pixel], dst_in_front: bool) {
        match *self {
            Span::Px(p) => blend_slices(dst, p.iter().copied(), dst_in_front),
            Span::Grey(g) => {
                blend_slices(dst, g.iter().map(|g| Pixel { c: [g[0], g[1], g[2]], t: [g[3]; 3] }), dst_in_front)
            }
        }
    }
}

/// 16-byte grey pixels of `b` (whole pixels at a 4-byte aligned address).
fn grey_of(b: &[u8]) -> Result<&[[f32; 4]]> {
    bytemuck::try_cast_slice(b)
        .map_err(|_| crate::error::Error::invalid("compositing: a grey chunk is not whole, aligned 16-byte pixels"))
}

impl Chunk<'_> {
    /// Each run of pixels that are not clear (or all pixels, for the raw
    /// forms), with its offset in the chunk.
    pub(super) fn runs(&self, mut f: impl FnMut(usize, Span<'_>)) -> Result<()> {
        match *self {
            Chunk::Raw(px) => {
                f(0, Span::Px(px));
                Ok(())
            }
            Chunk::Runs(b, n) => decode_runs(b, n, |at, px| f(at, Span::Px(px))),
            Chunk::Grey(b) => {
                f(0, Span::Grey(grey_of(b)?));
                Ok(())
            }
            Chunk::GreyRuns(b, n) => {
                decode_runs_of::<GREY_BYTES>(b, n, |at, run| f(at, Span::Grey(bytemuck::cast_slice(run))))
            }
        }
    }

    /// The chunk's pixels into `dst` (as many as it stands for).
    pub(super) fn place(&self, dst: &mut [Pixel]) -> Result<()> {
        if let Chunk::Runs(..) | Chunk::GreyRuns(..) = self {
            dst.fill(Pixel::CLEAR);
        }
        self.runs(|at, px| px.copy_to(&mut dst[at..at + px.len()]))
    }
}

/// The bit pattern of [`Pixel::CLEAR`]: a pixel is clear when it has
/// exactly these bits (so a -0.0 colour is not clear). Receivers do not
/// skip clear pixels outright: they blend the destination with CLEAR
/// there, which is what the raw path does to the bit (it turns a -0.0
/// colour into +0.0, and a non-finite transmittance in front makes the
/// colour NaN), without the bytes.
fn is_clear(p: &Pixel) -> bool {
    bytemuck::cast::<Pixel, [u32; 6]>(*p) == bytemuck::cast::<Pixel, [u32; 6]>(Pixel::CLEAR)
}

/// Run-length encoding of clear pixels (IceT's active-pixel encoding): per
/// run of pixels that are not clear, the clear pixels before it and its
/// length (two little-endian u32s), then its pixels; clear pixels at the
/// end are implied by the chunk's length. Writes `out` and returns true
/// only when that is shorter than the pixels themselves. A sample of 64
/// pixels first: with fewer than 8 of them clear the chunk goes raw
/// without a full scan (a dense chunk costs no pass over its bytes; one
/// under 1/8 clear would save little).
pub fn encode_runs(px: &[Pixel], out: &mut Vec<u8>) -> bool {
    encode_runs_of::<{ std::mem::size_of::<Pixel>() }>(px, out)
}

/// [`encode_runs`] with `B`-byte pixels on the wire: the pixels themselves
/// (24), or their grey form (16: colour and the first transmittance).
fn encode_runs_of<const B: usize>(px: &[Pixel], out: &mut Vec<u8>) -> bool {
    const SAMPLE: usize = 64;
    if px.is_empty() {
        return false;
    }
    // The sample at golden-ratio steps, so it spreads over the columns of
    // rows of any width (evenly spaced samples may all fall in one column).
    let at = |k: usize| ((k as f64 * 0.618_033_988_749_894_9).fract() * px.len() as f64) as usize;
    if (0..SAMPLE).filter(|&k| is_clear(&px[at(k).min(px.len() - 1)])).count() * 8 < SAMPLE {
        return false;
    }
    let (mut runs, mut active, mut prev_clear) = (0usize, 0usize, true);
    for p in px {
        let c = is_clear(p);
        active += !c as usize;
        runs += (!c && prev_clear) as usize;
        prev_clear = c;
    }
    let size = 8 * runs + B * active;
    if size >= B * px.len() || px.len() > u32::MAX as usize {
        return false;
    }
    out.clear();
    out.reserve(size);
    let mut i = 0;
    while i < px.len() {
        let s = i;
        while i < px.len() && is_clear(&px[i]) {
            i += 1;
        }
        if i == px.len() {
            break;
        }
        let a = i;
        while i < px.len() && !is_clear(&px[i]) {
            i += 1;
        }
        out.extend_from_slice(&((a - s) as u32).to_le_bytes());
        out.extend_from_slice(&((i - a) as u32).to_le_bytes());
        if B == GREY_BYTES {
            for p in &px[a..i] {
                out.extend_from_slice(bytemuck::bytes_of(&[p.c[0], p.c[1], p.c[2], p.t[0]]));
            }
        } else {
            out.extend_from_slice(bytemuck::cast_slice(&px[a..i]));
        }
    }
    debug_assert_eq!(out.len(), size);
    true
}

/// The runs of an [`encode_runs`] encoding of `n` pixels, with their
/// offsets; an error if the bytes are not such an encoding. `b` must be
/// aligned for pixels (it is the receive buffer, a `Vec<Pixel>`).
pub fn decode_runs(b: &[u8], n: usize, mut f: impl FnMut(usize, &[Pixel])) -> Result<()> {
    // Each run is whole pixels at a 4-byte aligned address (checked), and
    // pixels are 4-byte aligned: the cast cannot fail.
    decode_runs_of::<{ std::mem::size_of::<Pixel>() }>(b, n, |at, run| f(at, bytemuck::cast_slice(run)))
}

/// [`decode_runs`] for pixels of `B` bytes on the wire: each run's bytes.
fn decode_runs_of<const B: usize>(b: &[u8], n: usize, mut f: impl FnMut(usize, &[u8])) -> Result<()> {
    let bad = |what: &str| crate::error::Error::invalid(format!("compositing: a run-length encoded chunk {what}"));
    let (mut at, mut pos) = (0usize, 0usize);
    while at < b.len() {
        let word = |i: usize| b.get(i..i + 4).map(|w| u32::from_le_bytes(w.try_into().unwrap()) as usize);
        let (Some(skip), Some(take)) = (word(at), word(at + 4)) else {
            return Err(bad("ends inside a run's header"));
        };
        at += 8;
        pos = pos.checked_add(skip).filter(|&p| p <= n).ok_or_else(|| bad("skips past its pixels"))?;
        let end = pos.checked_add(take).filter(|&e| e <= n).ok_or_else(|| bad("runs past its pixels"))?;
        let len = take * B;
        let bytes = b.get(at..at + len).ok_or_else(|| bad("ends inside a run"))?;
        if take == 0 {
            return Err(bad("has an empty run"));
        }
        if !(bytes.as_ptr() as usize).is_multiple_of(4) {
            return Err(bad("is not aligned for pixels"));
        }
        f(pos, bytes);
        (pos, at) = (end, at + len);
    }
    Ok(())
}

pub(super) fn rect_bytes(r: &PixelRect) -> [u8; 32] {
    let mut out = [0u8; 32];
    for (i, v) in [r.x0, r.y0, r.w, r.h].into_iter().enumerate() {
        out[i * 8..i * 8 + 8].copy_from_slice(&(v as u64).to_le_bytes());
    }
    out
}

pub(super) fn rect_from(b: &[u8]) -> Result<PixelRect> {
    if b.len() != 32 {
        return Err(crate::error::Error::invalid(format!("compositing: a header of {} bytes, not 32", b.len())));
    }
    let u = |i: usize| u64::from_le_bytes(b[i * 8..i * 8 + 8].try_into().unwrap()) as usize;
    Ok(PixelRect { x0: u(0), y0: u(1), w: u(2), h: u(3) })
}
