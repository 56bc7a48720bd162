//! Compositing of the ranks' partial images in visibility order.
//!
//! Pure schedules ([`Plan`]) are separate from the executor ([`composite`]),
//! which runs a plan over any [`Comm`]. Strategies:
//!
//! * **Binary swap** (default), generalised to any rank count as radix-k:
//!   P is factored into rounds `k_0 k_1 ...` (all 2s when P is a power of two:
//!   classic binary swap; a prime P is a single direct-send round). In round r
//!   the ranks whose visibility positions differ only in mixed-radix digit r
//!   form a group; each holds the same piece of the image for adjacent blocks
//!   of the visibility order, splits it into `k_r` row bands, and keeps band d
//!   (its digit), receiving that band from the others and blending them in
//!   digit order. After the last round every rank owns a disjoint band of
//!   about 1/P of the image rows (image-plane decomposition).
//! * **Tree** (yt's scheme): positions pair up in log2 P rounds, the front
//!   one receiving the back one's whole image; the front-most rank ends with
//!   everything.
//!
//! Both are exact: the same "over" operations as a sequential front-to-back
//! blend, grouped differently (float rounding only).

use crate::camera::PixelRect;
use crate::comm::Comm;
use crate::error::Result;
use crate::image::{PartialImage, Pixel};
use std::ops::Range;

/// Compositing strategy.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Strategy {
    BinarySwap,
    Tree,
}

/// Factor P into rounds: 2s first (binary swap), then odd primes ascending.
pub fn factors(p: usize) -> Vec<usize> {
    let mut out = Vec::new();
    let mut n = p.max(1);
    let mut f = 2;
    while n > 1 {
        while n % f == 0 {
            out.push(f);
            n /= f;
        }
        f += 1;
        if f * f > n && n > 1 {
            out.push(n);
            break;
        }
    }
    out
}

/// Band `d` of `k` of a row range.
pub fn band(r: &Range<usize>, k: usize, d: usize) -> Range<usize> {
    let len = r.end - r.start;
    r.start + len * d / k..r.start + len * (d + 1) / k
}

/// The radix-k schedule for P ranks over an image of `height` rows.
#[derive(Clone, Debug)]
pub struct Plan {
    /// Rank at each visibility position (front first).
    pub order: Vec<usize>,
    pub factors: Vec<usize>,
    pub height: usize,
}

impl Plan {
    pub fn new(order: Vec<usize>, height: usize) -> Plan {
        let factors = factors(order.len());
        Plan { order, factors, height }
    }

    pub fn position_of(&self, rank: usize) -> usize {
        self.order.iter().position(|&r| r == rank).expect("rank in the order")
    }

    /// Mixed-radix digit `r` of position `p`.
    pub fn digit(&self, p: usize, r: usize) -> usize {
        let stride: usize = self.factors[..r].iter().product();
        (p / stride) % self.factors[r]
    }

    /// Positions of the group of position `p` in round `r`, by digit.
    pub fn group(&self, p: usize, r: usize) -> Vec<usize> {
        let stride: usize = self.factors[..r].iter().product();
        let base = p - self.digit(p, r) * stride;
        (0..self.factors[r]).map(|d| base + d * stride).collect()
    }

    /// Rows position `p` holds before round `r` (after `r` rounds).
    pub fn piece(&self, p: usize, r: usize) -> Range<usize> {
        let mut rows = 0..self.height;
        for i in 0..r {
            rows = band(&rows, self.factors[i], self.digit(p, i));
        }
        rows
    }

    /// Rows a rank owns at the end.
    pub fn final_rows(&self, rank: usize) -> Range<usize> {
        self.piece(self.position_of(rank), self.factors.len())
    }
}

const TAG_ROUND: u32 = 0x200;
const TAG_FINAL: u32 = 0x300;
const TAG_TREE: u32 = 0x400;

fn rows_rect(full: &PixelRect, rows: &Range<usize>) -> PixelRect {
    PixelRect { x0: full.x0, y0: rows.start, w: full.w, h: rows.end - rows.start }
}

/// The part of `img` inside `clip` (its rect shrunk to the overlap).
pub fn clip(img: &PartialImage, clip: &PixelRect) -> PartialImage {
    let r = img.rect.intersect(clip);
    if r.is_empty() {
        return PartialImage { rect: PixelRect::default(), pixels: Vec::new() };
    }
    img.crop(r)
}

/// `front` over `back`, on the bounding rectangle of both.
pub fn over(front: PartialImage, back: &PartialImage) -> PartialImage {
    if back.rect.is_empty() {
        return front;
    }
    if front.rect.is_empty() {
        return back.clone();
    }
    if front.rect.intersect(&back.rect) == back.rect {
        // The back image lies inside the front one: blend in place.
        let mut out = front;
        out.blend_from(back, true);
        return out;
    }
    let x0 = front.rect.x0.min(back.rect.x0);
    let y0 = front.rect.y0.min(back.rect.y0);
    let x1 = (front.rect.x0 + front.rect.w).max(back.rect.x0 + back.rect.w);
    let y1 = (front.rect.y0 + front.rect.h).max(back.rect.y0 + back.rect.h);
    let rect = PixelRect { x0, y0, w: x1 - x0, h: y1 - y0 };
    let mut out = front.crop(rect);
    out.blend_from(back, true);
    out
}

/// Statistics of one rank's compositing.
#[derive(Clone, Debug, Default)]
pub struct Stats {
    pub bytes_sent: u64,
    pub peak_pixels: usize,
}

/// Composite the ranks' partial images; returns each rank's final piece
/// (rows it owns, and its pixels) — the whole image on the front rank for
/// [`Strategy::Tree`], an empty piece elsewhere.
pub fn composite(
    comm: &dyn Comm,
    local: PartialImage,
    full: PixelRect,
    order: &[usize],
    strategy: Strategy,
    stats: &mut Stats,
) -> Result<(Range<usize>, PartialImage)> {
    composite_with(comm, local, full, order, strategy, Wire::default(), stats)
}

/// How the streamed chunks travel. Every choice gives the same image, bit
/// for bit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Wire {
    /// Run-length encode clear pixels where that is shorter (default on).
    pub rle: bool,
    /// Grey opacity: 16 bytes a pixel (colour and one transmittance) for
    /// each chunk whose pixels all have three equal transmittances, as
    /// grey-opacity renders make them (default off; the renders set it).
    pub grey: bool,
}

impl Default for Wire {
    fn default() -> Wire {
        Wire { rle: true, grey: false }
    }
}

/// [`composite`], with the chunks sent as `wire` says.
pub fn composite_with(
    comm: &dyn Comm,
    local: PartialImage,
    full: PixelRect,
    order: &[usize],
    strategy: Strategy,
    wire: Wire,
    stats: &mut Stats,
) -> Result<(Range<usize>, PartialImage)> {
    let me = comm.rank();
    let mut img = if full.intersect(&local.rect) == local.rect { local } else { clip(&local, &full) };
    stats.peak_pixels = stats.peak_pixels.max(img.pixels.len());
    let rows_all = full.y0..full.y0 + full.h;
    if comm.size() == 1 {
        return Ok((rows_all, img));
    }
    match strategy {
        Strategy::BinarySwap => {
            let plan = Plan::new(order.to_vec(), full.h);
            let p = plan.position_of(me);
            for r in 0..plan.factors.len() {
                crate::fault::enter(&format!("composite.{r}"), me)?;
                let piece = offset(&plan.piece(p, r), full.y0);
                let group = plan.group(p, r);
                let k = group.len();
                let d = plan.digit(p, r);
                let keep = rows_rect(&full, &band(&piece, k, d));
                if k == 2 && img.rect.intersect(&keep) == keep && !keep.is_empty() {
                    // A pair whose image holds the whole band it keeps: the
                    // peer's version arrives in chunks into one small buffer
                    // and is blended into this image's rows in place; then
                    // the image shrinks to the band (one move, no allocation).
                    let peer = order[group[1 - d]];
                    let tag = TAG_ROUND + r as u32;
                    // The two bands are disjoint rows of the image: split it.
                    let (w, y0) = (img.rect.w, img.rect.y0);
                    let held = img.pixels.len();
                    let cut = if d == 0 { keep.y0 + keep.h } else { keep.y0 };
                    let (a, b) = img.pixels.split_at_mut((cut - y0) * w);
                    let (mine, theirs, mine_rect, theirs_rect) = if d == 0 {
                        let (ra, rb) =
                            (rows_span(&img.rect, y0, cut), rows_span(&img.rect, cut, img.rect.y0 + img.rect.h));
                        (a, &*b, ra, rb)
                    } else {
                        let (ra, rb) =
                            (rows_span(&img.rect, y0, cut), rows_span(&img.rect, cut, img.rect.y0 + img.rect.h));
                        (b, &*a, rb, ra)
                    };
                    let src = PartialView { rect: theirs_rect, pixels: theirs };
                    let v = src.view(&rows_rect(&full, &band(&piece, k, 1 - d)));
                    let rect = rect_from(&comm.sendrecv_pair(peer, peer, tag, &rect_bytes(&v.rect))?)?;
                    stats.bytes_sent += 32;
                    exchange_blend(comm, peer, tag, wire, &v.to_rows(), rect, mine_rect, mine, d == 0, held, stats)?;
                    img = img_shrunk(img, keep);
                    continue;
                }
                // Exchange: the band each peer keeps goes straight from this
                // image's rows (no copy when they are whole rows), and each
                // incoming band is received into its own buffer, which then
                // serves as the blend's destination.
                let mut parts: Vec<Option<PartialImage>> = vec![None; k];
                for step in 1..k {
                    let to = (d + step) % k;
                    let from = (d + k - step) % k;
                    let v = View::of(&img, &rows_rect(&full, &band(&piece, k, to)));
                    let tag = TAG_ROUND + r as u32;
                    let hdr = comm.sendrecv_pair(order[group[to]], order[group[from]], tag, &rect_bytes(&v.rect))?;
                    let rect = rect_from(&hdr)?;
                    let mut got = PartialImage { rect, pixels: bytemuck::zeroed_vec(rect.area()) };
                    if k == 2 {
                        // Pairs always speak the chunked protocol (the peer
                        // may be blending in place, see above).
                        let peer = order[group[to]];
                        stats.bytes_sent += 32;
                        let held = img.pixels.len() + got.pixels.len();
                        let w = rect.w;
                        exchange_chunks(comm, peer, tag, wire, &v.to_rows(), rect, held, stats, |rows, chunk| {
                            chunk.place(&mut got.pixels[rows.start * w..rows.end * w])
                        })?;
                        parts[from] = Some(got);
                        continue;
                    }
                    let owned;
                    let body: &[u8] = match v.contiguous() {
                        Some(p) => bytemuck::cast_slice(p),
                        None => {
                            owned = v.to_vec();
                            bytemuck::cast_slice(&owned)
                        }
                    };
                    stats.bytes_sent += (body.len() + 32) as u64;
                    comm.sendrecv_into(
                        order[group[to]],
                        order[group[from]],
                        tag,
                        body,
                        bytemuck::cast_slice_mut(&mut got.pixels),
                    )?;
                    parts[from] = Some(got);
                }
                let held: usize = parts.iter().flatten().map(|x| x.pixels.len()).sum::<usize>() + img.pixels.len();
                stats.peak_pixels = stats.peak_pixels.max(held);
                img = blend_band(img, parts, d, &rows_rect(&full, &band(&piece, k, d)));
            }
            Ok((offset(&plan.final_rows(me), full.y0), img))
        }
        Strategy::Tree => {
            let p = order.iter().position(|&r| r == me).unwrap();
            let n = order.len();
            let mut step = 1;
            let mut round = 0;
            while step < n {
                crate::fault::enter(&format!("composite.{round}"), me)?;
                round += 1;
                // The back image streams to the front one in chunks (the
                // pairs' protocol, one way): blended in place when the front
                // image holds it, else received whole and put over it.
                let none = PixelRect::default();
                if p % (2 * step) == 0 {
                    if p + step < n {
                        let peer = order[p + step];
                        let rect = rect_from(&comm.sendrecv_pair(peer, peer, TAG_TREE, &rect_bytes(&none))?)?;
                        stats.bytes_sent += 32;
                        let empty = Rows { rect: none, view: View { rect: none, pixels: &[], stride: 0 } };
                        let held = img.pixels.len();
                        if img.rect.intersect(&rect) == rect {
                            let r = img.rect;
                            let px = &mut img.pixels;
                            exchange_blend(comm, peer, TAG_TREE, wire, &empty, rect, r, px, true, held, stats)?;
                        } else {
                            let mut got = PartialImage { rect, pixels: bytemuck::zeroed_vec(rect.area()) };
                            let w = rect.w;
                            exchange_chunks(
                                comm,
                                peer,
                                TAG_TREE,
                                wire,
                                &empty,
                                rect,
                                held + rect.area(),
                                stats,
                                |rows, c| c.place(&mut got.pixels[rows.start * w..rows.end * w]),
                            )?;
                            img = over(img, &got);
                        }
                    }
                } else if p % (2 * step) == step {
                    let peer = order[p - step];
                    let v = View::of(&img, &img.rect);
                    comm.sendrecv_pair(peer, peer, TAG_TREE, &rect_bytes(&v.rect))?;
                    stats.bytes_sent += 32;
                    let held = img.pixels.len();
                    exchange_chunks(comm, peer, TAG_TREE, wire, &v.to_rows(), none, held, stats, |_, _| Ok(()))?;
                    return Ok((0..0, PartialImage { rect: PixelRect::default(), pixels: Vec::new() }));
                }
                step *= 2;
            }
            Ok((rows_all, img))
        }
    }
}

/// Pixels per chunk of a streamed exchange (4 MiB of 24-byte pixels).
const CHUNK_PIXELS: usize = (4 << 20) / std::mem::size_of::<Pixel>();

/// Rows per chunk of a `w`-pixel-wide part.
fn chunk_rows(w: usize) -> usize {
    (CHUNK_PIXELS / w.max(1)).max(1)
}

/// Send `out` (rows of a part, in chunks of [`chunk_rows`]) to `peer` while
/// receiving its part `rect` the same way into one chunk-sized buffer,
/// handing each incoming chunk (rows of `rect`, relative) to `sink`. Both
/// sides of a pair always use this protocol. Chunks go as `wire` says
/// ([`encode_chunk`]); the receiver tells the forms apart by length.
#[allow(clippy::too_many_arguments)]
fn exchange_chunks(
    comm: &dyn Comm,
    peer: usize,
    tag: u32,
    wire: Wire,
    out: &Rows,
    rect: PixelRect,
    held: usize,
    stats: &mut Stats,
    mut sink: impl FnMut(Range<usize>, Chunk<'_>) -> Result<()>,
) -> Result<()> {
    let (cs, cr) = (chunk_rows(out.rect.w), chunk_rows(rect.w));
    let ns = if out.rect.is_empty() { 0 } else { out.rect.h.div_ceil(cs) };
    let nr = if rect.is_empty() { 0 } else { rect.h.div_ceil(cr) };
    let mut buf: Vec<Pixel> = bytemuck::zeroed_vec(if nr > 0 { cr.min(rect.h) * rect.w } else { 0 });
    stats.peak_pixels = stats.peak_pixels.max(held + buf.len());
    let mut scratch = Vec::new();
    let mut enc = Vec::new();
    let mut grey = Vec::new();
    for i in 0..ns.max(nr) {
        let send: &[Pixel] = if i < ns { out.chunk(i * cs, ((i + 1) * cs).min(out.rect.h), &mut scratch) } else { &[] };
        let bytes: &[u8] = encode_chunk(send, wire, &mut enc, &mut grey);
        let rows = if i < nr { (i * cr)..((i + 1) * cr).min(rect.h) } else { 0..0 };
        let got = &mut buf[..rows.len() * rect.w];
        stats.bytes_sent += bytes.len() as u64;
        let n = comm.sendrecv_upto(peer, peer, tag, bytes, bytemuck::cast_slice_mut(got))?;
        if !rows.is_empty() {
            // Told apart by length: 24 bytes a pixel is raw; in grey,
            // 16 bytes a pixel is raw grey and anything shorter grey runs;
            // else anything shorter is runs.
            let k = got.len();
            sink(rows, chunk_of(&bytemuck::cast_slice(got)[..n], k, wire)?)?;
        }
    }
    let extra = enc.capacity() + std::mem::size_of_val(grey.as_slice());
    stats.peak_pixels = stats.peak_pixels.max(held + buf.len() + extra.div_ceil(std::mem::size_of::<Pixel>()));
    Ok(())
}

/// Bytes of a pixel on the wire in grey opacity: colour and one
/// transmittance.
const GREY_BYTES: usize = 16;

/// The bytes to send for `px`: in grey (where every pixel's transmittances
/// are equal) 16-byte pixels, run-length encoded where shorter; otherwise
/// 24-byte pixels, run-length encoded where shorter (`wire.rle`). In grey
/// a chunk with unequal transmittances goes raw in 24 bytes a pixel (the
/// one form of that length).
fn encode_chunk<'a>(px: &'a [Pixel], wire: Wire, enc: &'a mut Vec<u8>, grey: &'a mut Vec<[f32; 4]>) -> &'a [u8] {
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
enum Chunk<'a> {
    Raw(&'a [Pixel]),
    Runs(&'a [u8], usize),
    Grey(&'a [u8]),
    GreyRuns(&'a [u8], usize),
}

/// The form of `b`, the bytes sent for `n` pixels, told by its length: 24
/// bytes a pixel is raw; in grey, 16 bytes a pixel is raw grey and anything
/// shorter grey runs; else anything shorter is runs. `b` must be aligned for
/// pixels.
fn chunk_of(b: &[u8], n: usize, wire: Wire) -> Result<Chunk<'_>> {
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
enum Span<'a> {
    Px(&'a [Pixel]),
    Grey(&'a [[f32; 4]]),
}

impl<'a> Span<'a> {
    fn len(&self) -> usize {
        match self {
            Span::Px(p) => p.len(),
            Span::Grey(g) => g.len(),
        }
    }
    fn slice(&self, a: usize, b: usize) -> Span<'a> {
        match *self {
            Span::Px(p) => Span::Px(&p[a..b]),
            Span::Grey(g) => Span::Grey(&g[a..b]),
        }
    }
    /// Into `dst` (of the same length).
    fn copy_to(&self, dst: &mut [Pixel]) {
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
    fn blend_to(&self, dst: &mut [Pixel], dst_in_front: bool) {
        match *self {
            Span::Px(p) => blend_slices(dst, p.iter().copied(), dst_in_front),
            Span::Grey(g) => {
                blend_slices(dst, g.iter().map(|g| Pixel { c: [g[0], g[1], g[2]], t: [g[3]; 3] }), dst_in_front)
            }
        }
    }
}

/// Pixels `at..at + len` of a rect `w` pixels wide, cut at its rows' ends:
/// `f(row, col, done, k)` for each piece of `k` pixels from `(row, col)`,
/// `done` pixels into the span.
fn row_pieces(w: usize, at: usize, len: usize, mut f: impl FnMut(usize, usize, usize, usize)) {
    let mut done = 0;
    while done < len {
        let (r, c) = ((at + done) / w, (at + done) % w);
        let k = (w - c).min(len - done);
        f(r, c, done, k);
        done += k;
    }
}

/// `dst[i]` over `src[i]` (`dst_in_front`) or under it.
#[inline(always)]
fn blend_slices(dst: &mut [Pixel], src: impl Iterator<Item = Pixel>, dst_in_front: bool) {
    if dst_in_front {
        for (d, s) in dst.iter_mut().zip(src) {
            *d = d.over(&s);
        }
    } else {
        for (d, s) in dst.iter_mut().zip(src) {
            *d = s.over(d);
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
    fn runs(&self, mut f: impl FnMut(usize, Span<'_>)) -> Result<()> {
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
    fn place(&self, dst: &mut [Pixel]) -> Result<()> {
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

/// [`exchange_chunks`], blending each incoming chunk into `dst` (whole rows
/// of `dst_rect`, which holds `rect`): `dst` over it when `dst_in_front`.
/// Clear pixels between runs are blended with CLEAR (see `is_clear`).
#[allow(clippy::too_many_arguments)]
fn exchange_blend(
    comm: &dyn Comm,
    peer: usize,
    tag: u32,
    wire: Wire,
    out: &Rows,
    rect: PixelRect,
    dst_rect: PixelRect,
    dst: &mut [Pixel],
    dst_in_front: bool,
    held: usize,
    stats: &mut Stats,
) -> Result<()> {
    let w = rect.w;
    if !rect.is_empty() && dst_rect.intersect(&rect) != rect {
        return Err(crate::error::Error::invalid(format!(
            "compositing: rank {peer}'s part {rect:?} is not inside this rank's rows {dst_rect:?}"
        )));
    }
    exchange_chunks(comm, peer, tag, wire, out, rect, held, stats, |rows, got| {
        if let Chunk::Raw(px) = got {
            let part = View {
                rect: PixelRect { x0: rect.x0, y0: rect.y0 + rows.start, w, h: rows.len() },
                pixels: px,
                stride: w,
            };
            blend_into(dst_rect, dst, &part, dst_in_front);
            return Ok(());
        }
        // Run by run; the clear pixels between runs are blended with CLEAR
        // (see `is_clear`). `dst_rect` holds `rect` (checked above).
        let at_dst =
            |r: usize, c: usize| (rect.y0 + rows.start + r - dst_rect.y0) * dst_rect.w + (rect.x0 + c - dst_rect.x0);
        let gap = |dst: &mut [Pixel], from: usize, to: usize| {
            row_pieces(w, from, to - from, |r, c, _, k| {
                let a = at_dst(r, c);
                blend_slices(&mut dst[a..a + k], std::iter::repeat(Pixel::CLEAR), dst_in_front)
            })
        };
        let mut next = 0;
        got.runs(|at, px| {
            gap(dst, next, at);
            row_pieces(w, at, px.len(), |r, c, done, k| {
                let a = at_dst(r, c);
                px.slice(done, done + k).blend_to(&mut dst[a..a + k], dst_in_front)
            });
            next = at + px.len();
        })?;
        gap(dst, next, rows.len() * w);
        Ok(())
    })
}

/// Rows `y0..y1` of an image of rect `r`.
fn rows_span(r: &PixelRect, y0: usize, y1: usize) -> PixelRect {
    PixelRect { x0: r.x0, y0, w: r.w, h: y1 - y0 }
}

/// Whole rows of an image, borrowed.
struct PartialView<'a> {
    rect: PixelRect,
    pixels: &'a [Pixel],
}

impl<'a> PartialView<'a> {
    fn view(&self, clip: &PixelRect) -> View<'a> {
        View::clipped(&self.rect, self.pixels, clip)
    }
}

/// `img` cut down to `keep` (which it holds), moving the rows in place.
fn img_shrunk(mut img: PartialImage, keep: PixelRect) -> PartialImage {
    if img.rect == keep {
        return img;
    }
    let w = img.rect.w;
    for r in 0..keep.h {
        let src = (keep.y0 + r - img.rect.y0) * w + (keep.x0 - img.rect.x0);
        img.pixels.copy_within(src..src + keep.w, r * keep.w);
    }
    img.pixels.truncate(keep.area());
    img.pixels.shrink_to_fit();
    img.rect = keep;
    img
}

/// The rows of a part to send: in place, copied chunk by chunk when the
/// part is narrower than its image.
struct Rows<'a> {
    rect: PixelRect,
    view: View<'a>,
}

impl Rows<'_> {
    fn chunk<'s>(&'s self, r0: usize, r1: usize, scratch: &'s mut Vec<Pixel>) -> &'s [Pixel] {
        let w = self.rect.w;
        if self.view.stride == w {
            return &self.view.pixels[r0 * w..r1 * w];
        }
        scratch.clear();
        for r in r0..r1 {
            scratch.extend_from_slice(self.view.row(r));
        }
        scratch
    }
}

/// A rectangle of an image's pixels, in place.
struct View<'a> {
    rect: PixelRect,
    /// From the rect's first pixel to its last, rows `stride` apart.
    pixels: &'a [Pixel],
    stride: usize,
}

impl<'a> View<'a> {
    fn of(img: &'a PartialImage, clip: &PixelRect) -> View<'a> {
        View::clipped(&img.rect, &img.pixels, clip)
    }

    /// The part of whole rows `pixels` (covering `rect`) inside `clip`.
    fn clipped(rect: &PixelRect, pixels: &'a [Pixel], clip: &PixelRect) -> View<'a> {
        let r = rect.intersect(clip);
        if r.is_empty() {
            return View { rect: PixelRect::default(), pixels: &[], stride: 0 };
        }
        let a = (r.y0 - rect.y0) * rect.w + (r.x0 - rect.x0);
        let end = a + (r.h - 1) * rect.w + r.w;
        View { rect: r, pixels: &pixels[a..end], stride: rect.w }
    }
    /// The pixels as one slice when the rows are adjacent.
    fn contiguous(&self) -> Option<&'a [Pixel]> {
        (self.rect.w == self.stride || self.rect.h <= 1).then_some(self.pixels)
    }
    fn row(&self, i: usize) -> &'a [Pixel] {
        &self.pixels[i * self.stride..i * self.stride + self.rect.w]
    }
    fn to_rows(&self) -> Rows<'a> {
        Rows { rect: self.rect, view: View { rect: self.rect, pixels: self.pixels, stride: self.stride } }
    }
    fn to_vec(&self) -> Vec<Pixel> {
        let mut out = Vec::with_capacity(self.rect.area());
        for i in 0..self.rect.h {
            out.extend_from_slice(self.row(i));
        }
        out
    }
}

fn rect_bytes(r: &PixelRect) -> [u8; 32] {
    let mut out = [0u8; 32];
    for (i, v) in [r.x0, r.y0, r.w, r.h].into_iter().enumerate() {
        out[i * 8..i * 8 + 8].copy_from_slice(&(v as u64).to_le_bytes());
    }
    out
}

fn rect_from(b: &[u8]) -> Result<PixelRect> {
    if b.len() != 32 {
        return Err(crate::error::Error::invalid(format!("compositing: a header of {} bytes, not 32", b.len())));
    }
    let u = |i: usize| u64::from_le_bytes(b[i * 8..i * 8 + 8].try_into().unwrap()) as usize;
    Ok(PixelRect { x0: u(0), y0: u(1), w: u(2), h: u(3) })
}

/// Blend `src` into `dst` where they overlap: `dst` over `src` when
/// `dst_in_front`, else `src` over `dst`.
fn blend_view(dst: &mut PartialImage, src: &View, dst_in_front: bool) {
    blend_into(dst.rect, &mut dst.pixels, src, dst_in_front)
}

/// [`blend_view`] into whole rows `dst` of rect `dst_rect`.
fn blend_into(dst_rect: PixelRect, dst: &mut [Pixel], src: &View, dst_in_front: bool) {
    let o = dst_rect.intersect(&src.rect);
    if o.is_empty() {
        return;
    }
    for row in o.y0..o.y0 + o.h {
        let a0 = (row - dst_rect.y0) * dst_rect.w + (o.x0 - dst_rect.x0);
        let s = &src.row(row - src.rect.y0)[o.x0 - src.rect.x0..o.x0 - src.rect.x0 + o.w];
        let d = &mut dst[a0..a0 + o.w];
        if dst_in_front {
            for (d, s) in d.iter_mut().zip(s) {
                *d = d.over(s);
            }
        } else {
            for (d, s) in d.iter_mut().zip(s) {
                *d = s.over(d);
            }
        }
    }
}

/// One round's blend of the band `keep`: this rank's image (digit `d`) and
/// the parts received (all other digits), front (digit 0) to back. When a
/// received part covers all the others it is the destination and nothing
/// is copied; otherwise the parts go onto their bounding rectangle.
fn blend_band(img: PartialImage, mut parts: Vec<Option<PartialImage>>, d: usize, keep: &PixelRect) -> PartialImage {
    let own = View::of(&img, keep);
    let rects: Vec<PixelRect> =
        (0..parts.len()).map(|e| if e == d { own.rect } else { parts[e].as_ref().unwrap().rect }).collect();
    let covers = |j: usize| rects.iter().all(|r| r.is_empty() || rects[j].intersect(r) == *r);
    let dest = (0..parts.len()).find(|&j| j != d && !rects[j].is_empty() && covers(j));
    let Some(j) = dest else {
        // The general case: own band first, the others over and under it.
        let mut acc = clip(&img, keep);
        drop(own);
        drop(img);
        for e in (0..d).rev() {
            acc = over(parts[e].take().unwrap(), &acc);
        }
        for part in parts.into_iter().skip(d + 1).flatten() {
            acc = over(acc, &part);
        }
        return acc;
    };
    let mut acc = parts[j].take().unwrap();
    for (e, part) in parts.iter().enumerate().skip(j + 1) {
        let v = if e == d { View::of(&img, keep) } else { View::of(part.as_ref().unwrap(), &rects[e]) };
        blend_view(&mut acc, &v, true);
    }
    for e in (0..j).rev() {
        let v = if e == d { View::of(&img, keep) } else { View::of(parts[e].as_ref().unwrap(), &rects[e]) };
        blend_view(&mut acc, &v, false);
    }
    acc
}

fn offset(r: &Range<usize>, y0: usize) -> Range<usize> {
    r.start + y0..r.end + y0
}

/// Assemble the final pieces on rank 0 (the whole image, CLEAR where no rank
/// drew). Each piece travels as one message: its rect (32 bytes), then its
/// pixels in a form of `wire` ([`encode_chunk`]).
pub fn gather_to_root(
    comm: &dyn Comm,
    piece: &PartialImage,
    full: PixelRect,
    wire: Wire,
    stats: &mut Stats,
) -> Result<Option<PartialImage>> {
    if comm.size() == 1 {
        return Ok(Some(piece.crop(full)));
    }
    if comm.rank() == 0 {
        let mut out = PartialImage::try_clear(full)?;
        let place = |out: &mut PartialImage, rect: PixelRect, at: usize, pixels: Span| {
            row_pieces(rect.w, at, pixels.len(), |row, col, done, k| {
                let a = (rect.y0 + row - full.y0) * full.w + (rect.x0 + col - full.x0);
                pixels.slice(done, done + k).copy_to(&mut out.pixels[a..a + k]);
            })
        };
        if !piece.rect.is_empty() {
            place(&mut out, piece.rect, 0, Span::Px(&piece.pixels));
        }
        for r in 1..comm.size() {
            let b = comm.recv(r, TAG_FINAL)?;
            let rect = rect_from(b.get(..32).unwrap_or(&b))?;
            if !rect.is_empty() && full.intersect(&rect) != rect {
                return Err(crate::error::Error::invalid(format!(
                    "compositing: rank {r}'s piece {rect:?} is outside the image {full:?}"
                )));
            }
            let body = &b[32..];
            // In place when the buffer is aligned for pixels, else copied
            // into an aligned one.
            let copy: Vec<Pixel>;
            let body: &[u8] = if (body.as_ptr() as usize).is_multiple_of(std::mem::align_of::<Pixel>()) {
                body
            } else {
                let mut c: Vec<Pixel> = bytemuck::zeroed_vec(body.len().div_ceil(std::mem::size_of::<Pixel>()));
                bytemuck::cast_slice_mut::<Pixel, u8>(&mut c)[..body.len()].copy_from_slice(body);
                copy = c;
                &bytemuck::cast_slice(&copy)[..body.len()]
            };
            if !rect.is_empty() {
                chunk_of(body, rect.area(), wire)?.runs(|at, px| place(&mut out, rect, at, px))?;
            }
        }
        Ok(Some(out))
    } else {
        let (mut enc, mut grey) = (Vec::new(), Vec::new());
        let body = encode_chunk(&piece.pixels, wire, &mut enc, &mut grey);
        let mut msg = Vec::with_capacity(32 + body.len());
        msg.extend_from_slice(&rect_bytes(&piece.rect));
        msg.extend_from_slice(body);
        stats.bytes_sent += msg.len() as u64;
        comm.send(0, TAG_FINAL, &msg)?;
        Ok(None)
    }
}
