//! The renderer's last stage: the holes a surface's uneven points leave between them closed
//! ([`fill_holes`]).

use priormap_formats::ClassId;

/// The classes of the `w × h` image held in `keys` (rows `pitch` apart, behind a margin of
/// `margin` pixels; `u32::MAX` where empty) into `class`. A splat covers only the pixel
/// centres in its point's footprint, so a surface sampled unevenly leaves empty pixels between
/// its points, a fifth of them or more, and fewer where its points lie closer together: an
/// image that holes more at one pose than at another would pull the best score towards the
/// poses that draw denser. So an empty pixel whose neighbours on two opposite sides (left and
/// right, above and below, or either diagonal) are drawn takes the class of its nearest
/// neighbour (smallest key): the holes close, and a silhouette, with drawn neighbours on one
/// side only, does not grow. This runs twice, the second time on the first one's image, so
/// that holes two pixels wide close too (the mean mIoU at the true pose over 100 simulated
/// frames rose from 0.605 to 0.609, and a few more frames localized within 30 cm). Neighbours outside the image count as empty, as
/// on the GPU (the ring of pixels around the image is cleared for it: `margin` must be at
/// least 1). `scratch` holds the passes' images.
#[inline(always)]
pub(super) fn fill_holes(
    keys: &mut [u32],
    pitch: usize,
    margin: usize,
    w: usize,
    h: usize,
    class: &mut Vec<u8>,
    scratch: &mut FillScratch,
) {
    const EMPTY: u32 = u32::MAX;
    // The ring around the image, empty.
    let first = margin * pitch + margin;
    for v in [margin - 1, margin + h] {
        let row = v * pitch + margin - 1;
        keys[row..row + w + 2].fill(EMPTY);
    }
    for v in 0..h {
        keys[first + v * pitch - 1] = EMPTY;
        keys[first + v * pitch + w] = EMPTY;
    }
    // The passes write the image's pixels only: the ring around it stays empty from when the
    // buffers were laid out.
    let layout = [keys.len(), pitch, first];
    if scratch.layout != layout {
        scratch.once.clear();
        scratch.once.resize(keys.len(), EMPTY);
        scratch.layout = layout;
    }
    // The second pass writes the classes (the low byte of each key) straight away.
    let once = &mut scratch.once;
    fill_pass(keys, once, (first, pitch), first, pitch, w, h, |k| k);
    class.clear();
    class.resize(w * h, ClassId::UNLABELED.0);
    let unlabeled = ClassId::UNLABELED.0;
    let to_class = |k: u32| if k == EMPTY { unlabeled } else { k as u8 };
    fill_pass(once, class, (0, w), first, pitch, w, h, to_class);
}

/// The image of [`fill_holes`]' first pass, reused between renderings.
#[derive(Debug, Clone, Default)]
pub(super) struct FillScratch {
    /// Laid out as the z-buffer.
    once: Vec<u32>,
    /// The z-buffer's length, pitch and first pixel they are laid out for.
    layout: [usize; 3],
}

/// One pass of [`fill_holes`]: the image of `from` (its first pixel at `first`, rows `pitch`
/// apart, an empty ring around it) into `to` (its first pixel and row pitch `to_at`), holes
/// between opposite drawn neighbours closed, each key written as `convert` makes it.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn fill_pass<T>(
    from: &[u32],
    to: &mut [T],
    to_at: (usize, usize),
    first: usize,
    pitch: usize,
    w: usize,
    h: usize,
    convert: impl Fn(u32) -> T,
) {
    const EMPTY: u32 = u32::MAX;
    for v in 0..h {
        // The row and the rows above and below it, each from one pixel left of the image to
        // one right of it.
        let at = |dv: usize| {
            let start = first + (v + dv) * pitch - pitch - 1;
            &from[start..start + w + 2]
        };
        let (above, row, below) = (at(0), at(1), at(2));
        let (l, c, r) = (&row[..w], &row[1..w + 1], &row[2..]);
        let (ul, u, ur) = (&above[..w], &above[1..w + 1], &above[2..]);
        let (dl, d, dr) = (&below[..w], &below[1..w + 1], &below[2..]);
        let out = &mut to[to_at.0 + v * to_at.1..to_at.0 + v * to_at.1 + w];
        // A hole is filled where both pixels of one of the four opposite pairs are drawn:
        // where the smaller of the pairs' larger keys is not empty (empty is the largest).
        for i in 0..w {
            let pairs = [(l[i], r[i]), (u[i], d[i]), (ul[i], dr[i]), (ur[i], dl[i])];
            let nearest = pairs.iter().fold(EMPTY, |m, &(a, b)| m.min(a.min(b)));
            let both = pairs.iter().fold(EMPTY, |m, &(a, b)| m.min(a.max(b)));
            let filled = if both == EMPTY { EMPTY } else { nearest };
            out[i] = convert(if c[i] == EMPTY { filled } else { c[i] });
        }
    }
}
