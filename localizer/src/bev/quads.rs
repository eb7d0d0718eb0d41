//! Four sibling nodes bounded in one pass: per class and cell, four bits saying whether the
//! class lies within a pooled window at the cell and at the cells `half` to the east, north
//! and north-east. A node of level h + 1 splits into four of level h, 2^h cells apart, so the
//! quads of level h give all four children's hits from one read per patch cell (or block),
//! where bounding them one by one takes four.

use rayon::prelude::*;

use super::count::{CLASS_BITS, SEARCH_CLASSES};

/// Per class id below [`SEARCH_CLASSES`], the quads of one level: four bits per cell, two
/// cells per byte (the even cell in the low half). Classes absent from the grid (and class 0,
/// the empty class) have none.
pub(super) struct Quads {
    per_class: Vec<Vec<u8>>,
}

impl Quads {
    /// The quads of pooled cells `pooled` (a `w` × `h` grid; bit c set where the window holds
    /// class c) for siblings `half` cells apart (off the grid counts as holding nothing).
    pub fn new(pooled: &[u32], w: usize, h: usize, half: usize) -> Quads {
        let present = pooled.iter().fold(0, |a, &v| a | v) & CLASS_BITS;
        let per_class = (0..SEARCH_CLASSES)
            .into_par_iter()
            .map(|c| {
                if c == 0 || present >> c & 1 == 0 {
                    return Vec::new();
                }
                let has = |x: usize, y: usize| -> u8 {
                    u8::from(x < w && y < h && pooled[y * w + x] >> c & 1 != 0)
                };
                let mut out = vec![0u8; (w * h).div_ceil(2)];
                for y in 0..h {
                    for x in 0..w {
                        let quad = has(x, y)
                            | has(x + half, y) << 1
                            | has(x, y + half) << 2
                            | has(x + half, y + half) << 3;
                        let i = y * w + x;
                        out[i >> 1] |= quad << ((i & 1) << 2);
                    }
                }
                out
            })
            .collect();
        Quads { per_class }
    }

    /// The quads of `class`, or `None` where the grid has none of it.
    pub fn of(&self, class: u8) -> Option<&[u8]> {
        self.per_class
            .get(class as usize)
            .filter(|q| !q.is_empty())
            .map(Vec::as_slice)
    }

    /// Per sibling (the cell, east, north, north-east), the sum of `weights` over the cells
    /// `base + offs` whose quad says `class` is there; `weights` of `None` weighs each 1.
    #[inline]
    pub fn hits(q: &[u8], base: isize, offs: &[i32], weights: Option<&[u32]>) -> [u32; 4] {
        let mut acc = [0u32; 4];
        match weights {
            None => {
                for &off in offs {
                    let row = &MASKS[quad_at(q, base + off as isize)];
                    for k in 0..4 {
                        acc[k] += row[k] & 1;
                    }
                }
            }
            Some(weights) => {
                for (&off, &wt) in offs.iter().zip(weights) {
                    let row = &MASKS[quad_at(q, base + off as isize)];
                    for k in 0..4 {
                        acc[k] += row[k] & wt;
                    }
                }
            }
        }
        acc
    }
}

/// The quad of cell `i`.
#[inline]
fn quad_at(q: &[u8], i: isize) -> usize {
    let i = i as usize;
    usize::from(q[i >> 1] >> ((i & 1) << 2) & 15)
}

/// Per quad, its four bits as masks (0 or all ones).
const MASKS: [[u32; 4]; 16] = {
    let mut t = [[0u32; 4]; 16];
    let mut n = 0;
    while n < 16 {
        let mut k = 0;
        while k < 4 {
            t[n][k] = 0u32.wrapping_sub((n as u32 >> k) & 1);
            k += 1;
        }
        n += 1;
    }
    t
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_quad_read_counts_as_four_reads_of_the_pooled_cells() {
        let (w, h, half) = (37usize, 23usize, 4usize);
        let pooled: Vec<u32> = (0..w * h)
            .map(|i| 1u32 << (1 + (i * 7 + i / 5) % 3) | 1 << (1 + i % 2))
            .collect();
        let quads = Quads::new(&pooled, w, h, half);
        assert!(quads.of(0).is_none() && quads.of(9).is_none());
        let offs: Vec<i32> = (0..300).map(|k| k * 13 % 400).collect();
        let weights: Vec<u32> = (0..300).map(|k| 1 + k % 5).collect();
        let base = 90isize;
        for class in 1..=3u8 {
            let q = quads.of(class).unwrap();
            let plain = Quads::hits(q, base, &offs, None);
            let weighted = Quads::hits(q, base, &offs, Some(&weights));
            for (k, (dx, dy)) in [(0, 0), (half, 0), (0, half), (half, half)]
                .into_iter()
                .enumerate()
            {
                let has = |i: usize| {
                    let (x, y) = (i % w + dx, i / w + dy);
                    x < w && y < h && pooled[y * w + x] >> class & 1 != 0
                };
                let cells = offs.iter().map(|&o| (base + o as isize) as usize);
                let count = cells.clone().filter(|&i| has(i)).count();
                let sum: u32 = cells
                    .zip(&weights)
                    .filter(|(i, _)| has(*i))
                    .map(|(_, &wt)| wt)
                    .sum();
                assert_eq!(
                    (plain[k] as usize, weighted[k]),
                    (count, sum),
                    "class {class}, sibling {k}"
                );
            }
        }
    }
}
