//! The counting kernels of the bird's-eye search: how many of a patch's cells land on each
//! scored class of a grid. A histogram in memory (`counts[class] += 1`) makes each cell wait
//! for the store of the one before when neighbours share a class, as they mostly do; here each
//! cell adds a one-hot word from a table to a register instead: 8-bit lanes, one per scored
//! class, emptied into 32-bit totals every 255 cells.

/// Class ids the search tells apart (the taxonomy has 23): each has a bit in a pooled cell.
pub const SEARCH_CLASSES: u8 = 24;
/// The class bits of a pooled cell.
pub(super) const CLASS_BITS: u32 = (1 << SEARCH_CLASSES) - 1;

/// A class id the search tells apart, or 0 (empty).
#[inline]
pub(super) fn sanitize(class: u8) -> u8 {
    if class < SEARCH_CLASSES {
        class
    } else {
        0
    }
}

/// Lanes per word.
const LANES: usize = 8;
/// Words of lanes: 32 classes at most.
const WORDS: usize = 4;
/// Cells added before the 8-bit lanes are emptied.
const FLUSH: usize = 255;

/// The scored classes of a patch, each with its slot (its index), and the one-hot words.
pub(super) struct ScoredClasses {
    /// (class, patch cells of it), in slot order.
    pub classes: Vec<(u8, usize)>,
    /// Per grid value: the lane of its slot set to 1 (all zero for classes not scored).
    table: Box<[[u64; WORDS]; 256]>,
    /// Words in use: ⌈slots / 8⌉.
    words: usize,
}

/// Counts per slot.
pub(super) type SlotCounts = [u32; LANES * WORDS];

impl ScoredClasses {
    /// `classes`: (class, patch cells of it); at most 32 are used (more is not a patch of
    /// this taxonomy).
    pub fn new(mut classes: Vec<(u8, usize)>) -> ScoredClasses {
        classes.truncate(LANES * WORDS);
        let mut table = Box::new([[0u64; WORDS]; 256]);
        for (slot, &(class, _)) in classes.iter().enumerate() {
            table[class as usize][slot / LANES] |= 1u64 << (8 * (slot % LANES));
        }
        let words = classes.len().div_ceil(LANES).max(1);
        ScoredClasses {
            classes,
            table,
            words,
        }
    }

    /// For grid cells `classes[base + off]`: the slot of each one's class added to `out`.
    #[inline]
    pub fn count(&self, classes: &[u8], base: isize, offs: &[i32], out: &mut SlotCounts) {
        match self.words {
            1 => self.count_words::<1>(classes, base, offs, out),
            2 => self.count_words::<2>(classes, base, offs, out),
            3 => self.count_words::<3>(classes, base, offs, out),
            _ => self.count_words::<4>(classes, base, offs, out),
        }
    }

    #[inline]
    fn count_words<const N: usize>(
        &self,
        classes: &[u8],
        base: isize,
        offs: &[i32],
        out: &mut SlotCounts,
    ) {
        for chunk in offs.chunks(FLUSH) {
            let mut acc = [0u64; N];
            for &off in chunk {
                let row = &self.table[classes[(base + off as isize) as usize] as usize];
                for w in 0..N {
                    acc[w] += row[w];
                }
            }
            empty_lanes(&acc, out);
        }
    }
}

/// The 8-bit lanes of `acc` added to `out`.
#[inline]
fn empty_lanes<const N: usize>(acc: &[u64; N], out: &mut SlotCounts) {
    for (w, word) in acc.iter().enumerate() {
        for lane in 0..LANES {
            out[w * LANES + lane] += ((word >> (8 * lane)) & 0xff) as u32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lane_counts_equal_a_histogram_past_the_flush() {
        let values: Vec<u8> = (0..2000u32)
            .map(|i| ((i * 7 + i / 13) % 20) as u8)
            .collect();
        let offs: Vec<i32> = (0..1500).map(|i| i * 3 % 1990).collect();
        let classes: Vec<(u8, usize)> = (1..20u8).step_by(2).map(|c| (c, 1)).collect();
        let scored = ScoredClasses::new(classes.clone());
        let mut lanes = [0u32; 32];
        scored.count(&values, 5, &offs, &mut lanes);
        for (slot, &(c, _)) in classes.iter().enumerate() {
            let expected = offs
                .iter()
                .filter(|&&o| values[(5 + o) as usize] == c)
                .count();
            assert_eq!(lanes[slot] as usize, expected, "class {c}");
        }
        assert!(lanes[classes.len()..].iter().all(|&n| n == 0));
    }
}
