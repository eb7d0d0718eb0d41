//! Scoring a rendering against the wearable's segmentation by mean intersection over union.
//!
//! The exact definition: over the pixels where the segmentation holds a static map class
//! (unlabeled pixels and dynamic classes such as person or car are ignored, so a car in front
//! of the camera does not drag the score down), for each class c present in either image,
//! IoU_c = |seg = c ∧ render = c| / |seg = c ∨ render = c|; empty rendered pixels belong to no
//! class. A class counts in full when it covers at least `min_share` of the scored pixels in
//! one of the two images (the larger of its two counts), and in proportion below that, so
//! that a few stray pixels of segmentation noise weigh little. mIoU is the weighted mean
//! Σ a_c IoU_c / Σ a_c of the classes' IoU with these weights a_c = min(1, n_c / (min_share ·
//! scored pixels)), n_c the larger count; the weighted variant multiplies a_c by the class's
//! weight w_c. The weights change continuously with the counts, and the segmentation's own
//! count bounds a class's weight from below: a class the camera sees cannot leave the score
//! by not being rendered. (A threshold on the two counts together would make a small class
//! that renders poorly, such as a pole a pixel wide, drop out of the mean at poses where it
//! is drawn smaller, and those poses would score higher.)
//!
//! ```
//! use priormap_localizer::score::{Segmentation, miou};
//! use priormap_formats::ClassId;
//!
//! let (road, sidewalk) = (ClassId::ROAD.0, ClassId::SIDEWALK.0);
//! let seg = Segmentation::new(2, 2, vec![road, road, sidewalk, sidewalk]).unwrap();
//! // One sidewalk pixel rendered as road: road 2/3, sidewalk 1/2.
//! let score = miou(&seg.class, &[road, road, road, sidewalk], None);
//! assert!((score - (2.0 / 3.0 + 0.5) / 2.0).abs() < 1e-12);
//! ```

use priormap_formats::ClassId;

/// Classes the score counts (the taxonomy's ids fit below this).
pub const CLASS_SLOTS: usize = 32;

/// A segmentation image in the map's taxonomy, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Segmentation {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Class per pixel; anything that is not a static map class is ignored.
    pub class: Vec<u8>,
}

impl Segmentation {
    /// A segmentation of `width × height` pixels; `None` if the sizes disagree.
    pub fn new(width: u32, height: u32, class: Vec<u8>) -> Option<Segmentation> {
        (class.len() == (width as usize) * (height as usize)).then_some(Segmentation {
            width,
            height,
            class: class
                .into_iter()
                .map(|c| if scored(c) { c } else { IGNORED })
                .collect(),
        })
    }

    /// The segmentation at `width × height` (smaller), each pixel the most frequent value of
    /// the block it covers, ignored pixels included (so stray labels in the sky stay out).
    pub fn downsampled(&self, width: u32, height: u32) -> Segmentation {
        let (w, h) = (width.max(1), height.max(1));
        let mut out = Vec::with_capacity((w * h) as usize);
        for v in 0..h {
            let (y0, y1) = (
                v * self.height / h,
                ((v + 1) * self.height / h).max(v * self.height / h + 1),
            );
            for u in 0..w {
                let (x0, x1) = (
                    u * self.width / w,
                    ((u + 1) * self.width / w).max(u * self.width / w + 1),
                );
                let mut counts = [0u32; CLASS_SLOTS];
                let mut ignored = 0;
                for y in y0..y1.min(self.height) {
                    for x in x0..x1.min(self.width) {
                        match self.class[(y * self.width + x) as usize] {
                            IGNORED => ignored += 1,
                            c => counts[c as usize % CLASS_SLOTS] += 1,
                        }
                    }
                }
                let best = (0..CLASS_SLOTS).max_by_key(|&c| (counts[c], std::cmp::Reverse(c)));
                out.push(match best {
                    Some(c) if counts[c] > ignored => c as u8,
                    _ => IGNORED,
                });
            }
        }
        Segmentation {
            width: w,
            height: h,
            class: out,
        }
    }

    /// The share of pixels holding a scored class, 0 to 1.
    pub fn labelled_share(&self) -> f64 {
        let n = self.class.iter().filter(|&&c| c != IGNORED).count();
        n as f64 / self.class.len().max(1) as f64
    }
}

/// Marks pixels the score ignores.
pub const IGNORED: u8 = u8::MAX;

/// Whether class `c` takes part in the score: a static map class.
fn scored(c: u8) -> bool {
    (c as usize) < CLASS_SLOTS && ClassId(c).is_static_labelled()
}

/// Intersection and union counts per class of one rendering.
#[derive(Debug, Clone, PartialEq)]
pub struct Confusion {
    /// Scored pixels of the segmentation.
    pub scored: u32,
    /// Pixels of class c in the segmentation.
    pub segmented: [u32; CLASS_SLOTS],
    /// Scored pixels of class c in the rendering.
    pub rendered: [u32; CLASS_SLOTS],
    /// Pixels where both images hold class c.
    pub intersection: [u32; CLASS_SLOTS],
    /// Pixels where either does.
    pub union: [u32; CLASS_SLOTS],
}

/// Counts intersection and union per class over the scored pixels of `seg`.
pub fn confusion(seg: &[u8], rendered: &[u8]) -> Confusion {
    // Compiled for the widest vector instructions the CPU has, chosen at run time.
    let pairs = pulp::Arch::new().dispatch(Counting { seg, rendered });
    from_pairs(&pairs)
}

/// Rows of the pair counts: one per class, and the ignored pixels'.
const ROWS: usize = CLASS_SLOTS + 1;

/// [`confusion`]'s arguments, for [`pulp`]'s dispatch.
struct Counting<'a> {
    seg: &'a [u8],
    rendered: &'a [u8],
}

impl pulp::WithSimd for Counting<'_> {
    type Output = [[u32; ROWS * CLASS_SLOTS]; LANES];

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> Self::Output {
        count_pairs(self.seg, self.rendered)
    }
}

/// The index of a (segmentation, rendering) pair of classes among the counts: ignored pixels
/// go to the last row, anything but a scored class to column 0.
#[inline(always)]
fn pair_index(seg: u8, rendered: u8) -> u16 {
    let row = (seg as u16).min(CLASS_SLOTS as u16);
    let r = rendered as u16;
    let col = if r < CLASS_SLOTS as u16 { r } else { 0 };
    row * CLASS_SLOTS as u16 + col
}

/// One count per (segmentation, rendering) pair of classes, in LANES interleaved copies so
/// that neighbouring pixels (mostly the same pair) do not wait on each other's count. Images
/// are mostly even areas: a block of pixels that all hold one pair (checked in vector lanes)
/// is counted at once; the others' indices are worked out a block at a time first, so that
/// that part vectorizes too.
#[inline(always)]
fn count_pairs(seg: &[u8], rendered: &[u8]) -> [[u32; ROWS * CLASS_SLOTS]; LANES] {
    const BLOCK: usize = 64;
    let mut pairs = [[0u32; ROWS * CLASS_SLOTS]; LANES];
    let n = seg.len().min(rendered.len());
    let (seg, rendered) = (&seg[..n], &rendered[..n]);
    let mut indices = [0u16; BLOCK];
    let blocks = seg.chunks_exact(BLOCK).zip(rendered.chunks_exact(BLOCK));
    for (s, r) in blocks {
        let (s0, r0) = (s[0], r[0]);
        let even = s
            .iter()
            .zip(r)
            .fold(true, |even, (&a, &b)| even & (a == s0) & (b == r0));
        if even {
            pairs[0][pair_index(s0, r0) as usize] += BLOCK as u32;
            continue;
        }
        for ((index, &a), &b) in indices.iter_mut().zip(s).zip(r) {
            *index = pair_index(a, b);
        }
        for run in indices.chunks_exact(LANES) {
            for lane in 0..LANES {
                pairs[lane][run[lane] as usize] += 1;
            }
        }
    }
    let whole = n / BLOCK * BLOCK;
    for (&a, &b) in seg[whole..].iter().zip(&rendered[whole..]) {
        pairs[0][pair_index(a, b) as usize] += 1;
    }
    pairs
}

/// The per-class counts from the pair counts.
fn from_pairs(pairs: &[[u32; ROWS * CLASS_SLOTS]; LANES]) -> Confusion {
    let count = |row: usize, col: usize| {
        pairs
            .iter()
            .map(|p| p[row * CLASS_SLOTS + col])
            .sum::<u32>()
    };
    let unlabeled = ClassId::UNLABELED.0 as usize;
    let mut inter = [0u32; CLASS_SLOTS];
    let mut seg_n = [0u32; CLASS_SLOTS];
    let mut ren_n = [0u32; CLASS_SLOTS];
    for (s, (seg, inter)) in seg_n.iter_mut().zip(&mut inter).enumerate() {
        for (r, ren) in ren_n.iter_mut().enumerate() {
            let n = count(s, r);
            *seg += n;
            if r != unlabeled {
                *ren += n;
                if r == s {
                    *inter = n;
                }
            }
        }
    }
    let union = std::array::from_fn(|c| seg_n[c] + ren_n[c] - inter[c]);
    Confusion {
        scored: seg_n.iter().sum(),
        segmented: seg_n,
        rendered: ren_n,
        intersection: inter,
        union,
    }
}

/// Interleaved copies of the counts in [`confusion`].
const LANES: usize = 4;

impl Confusion {
    /// mIoU over the classes that count (see the module), optionally weighted per class.
    pub fn miou(&self, weights: Option<&[f64; CLASS_SLOTS]>, min_share: f64) -> f64 {
        let min_pixels = (min_share * self.scored as f64).max(1.0);
        let (mut sum, mut total) = (0.0, 0.0);
        for c in 0..CLASS_SLOTS {
            if self.union[c] == 0 {
                continue;
            }
            let seen = self.segmented[c].max(self.rendered[c]) as f64;
            let w = weights.map_or(1.0, |w| w[c]) * (seen / min_pixels).min(1.0);
            sum += w * self.intersection[c] as f64 / self.union[c] as f64;
            total += w;
        }
        if total > 0.0 {
            sum / total
        } else {
            0.0
        }
    }
}

/// mIoU of `rendered` against a segmentation's pixels (see the module's definition), every
/// class present counting.
pub fn miou(seg: &[u8], rendered: &[u8], weights: Option<&[f64; CLASS_SLOTS]>) -> f64 {
    confusion(seg, rendered).miou(weights, 0.0)
}

/// Weights that count crosswalks and tactile plates three times, curbs and ramps twice.
pub fn crossing_weights() -> [f64; CLASS_SLOTS] {
    let mut w = [1.0; CLASS_SLOTS];
    for c in [
        ClassId::CROSSWALK,
        ClassId::TACTILE_WARNING,
        ClassId::TACTILE_GUIDING,
    ] {
        w[c.0 as usize] = 3.0;
    }
    for c in [ClassId::CURB, ClassId::CURB_RAMP] {
        w[c.0 as usize] = 2.0;
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_interleaved_counts_equal_a_plain_count() {
        // Runs of equal pairs (as in images): short ones, and long ones that fill whole
        // blocks counted at once; ignored pixels, empty renderings, and a length that is not
        // a multiple of the blocks or of the interleaving.
        for (seg_run, rendered_run) in [(7, 11), (150, 230)] {
            counts_agree(2051, seg_run, rendered_run);
        }
    }

    fn counts_agree(n: usize, seg_run: usize, rendered_run: usize) {
        let seg: Vec<u8> = (0..n)
            .map(|i| match (i / seg_run) % 5 {
                0 => IGNORED,
                k => k as u8,
            })
            .collect();
        let rendered: Vec<u8> = (0..n).map(|i| ((i / rendered_run) % 4) as u8).collect();
        let c = confusion(&seg, &rendered);
        let (mut inter, mut seg_n, mut ren_n) =
            ([0u32; CLASS_SLOTS], [0; CLASS_SLOTS], [0; CLASS_SLOTS]);
        for (&s, &r) in seg.iter().zip(&rendered) {
            if s == IGNORED {
                continue;
            }
            seg_n[s as usize] += 1;
            if r != ClassId::UNLABELED.0 {
                ren_n[r as usize] += 1;
                inter[s as usize] += u32::from(r == s);
            }
        }
        assert_eq!(c.intersection, inter);
        assert_eq!(c.scored, seg_n.iter().sum::<u32>());
        for k in 0..CLASS_SLOTS {
            assert_eq!(c.segmented[k], seg_n[k]);
            assert_eq!(c.rendered[k], ren_n[k]);
            assert_eq!(c.union[k], seg_n[k] + ren_n[k] - inter[k]);
        }
    }

    #[test]
    fn dynamic_and_unlabeled_pixels_do_not_count() {
        let (road, car) = (ClassId::ROAD.0, ClassId::CAR.0);
        let seg = Segmentation::new(4, 1, vec![road, car, 0, road]).unwrap();
        // The rendering sees the road behind the car and a building where nothing was labelled.
        let rendered = [road, road, ClassId::BUILDING.0, road];
        assert_eq!(miou(&seg.class, &rendered, None), 1.0);
        assert!((seg.labelled_share() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn a_class_seen_cannot_leave_the_score_by_not_being_drawn() {
        // 1000 pixels: road, and a pole over 0.4% of them (under the 0.5% share).
        let (road, pole) = (ClassId::ROAD.0, ClassId::POLE.0);
        let seg: Vec<u8> = (0..1000).map(|i| if i < 4 { pole } else { road }).collect();
        let score = |rendered: &[u8]| confusion(&seg, rendered).miou(None, 0.005);
        let right = score(&seg);
        let without_pole = score(&[road; 1000]);
        // The pole weighs 4/5 of a class, its IoU 0: (0.996 + 0) / 1.8.
        assert!((right - 1.0).abs() < 1e-12);
        assert!((without_pole - 0.996 / 1.8).abs() < 1e-9, "{without_pole}");
        // One pole pixel more drawn in the wrong place changes the score a little, not a jump.
        let mut stray = seg.clone();
        stray[500] = pole;
        assert!((score(&stray) - right).abs() < 0.2);
    }

    #[test]
    fn downsampling_takes_the_block_majority() {
        let (r, s) = (ClassId::ROAD.0, ClassId::SIDEWALK.0);
        let seg = Segmentation::new(4, 2, vec![r, r, s, s, r, s, s, s]).unwrap();
        let small = seg.downsampled(2, 1);
        assert_eq!(small.class, vec![r, s]);
    }
}
