//! The counting kernels of the bird's-eye search: how many of a patch's cells land on each
//! scored class of a grid. A histogram in memory (`counts[class] += 1`) makes each cell wait
//! for the store of the one before when neighbours share a class, as they mostly do; here each
//! cell adds a one-hot word from a table to a register instead: 8-bit lanes, one per scored
//! class, emptied into 32-bit totals every 255 cells.

/// Class ids the search tells apart (the taxonomy has 23): each has a bit in a pooled cell,
/// whose top byte holds one class id.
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

    /// For pooled cells `pooled[base + off]`: the slot of the class in each one's top byte
    /// added to `out`, and how many hold `class` in their bit set (0 counts none).
    #[inline]
    pub fn count_pooled<P: Pooled + ?Sized>(
        &self,
        pooled: &P,
        base: isize,
        offs: &[i32],
        class: u8,
        out: &mut SlotCounts,
    ) -> u32 {
        match self.words {
            1 => self.count_pooled_words::<1, P>(pooled, base, offs, class, out),
            2 => self.count_pooled_words::<2, P>(pooled, base, offs, class, out),
            3 => self.count_pooled_words::<3, P>(pooled, base, offs, class, out),
            _ => self.count_pooled_words::<4, P>(pooled, base, offs, class, out),
        }
    }

    #[inline]
    fn count_pooled_words<const N: usize, P: Pooled + ?Sized>(
        &self,
        pooled: &P,
        base: isize,
        offs: &[i32],
        class: u8,
        out: &mut SlotCounts,
    ) -> u32 {
        let bit = if class == 0 { 0 } else { 1u32 << class };
        let mut hits = 0;
        for chunk in offs.chunks(FLUSH) {
            let mut acc = [0u64; N];
            for &off in chunk {
                let v = pooled.at((base + off as isize) as usize);
                hits += u32::from(v & bit != 0);
                let row = &self.table[(v >> 24) as usize];
                for w in 0..N {
                    acc[w] += row[w];
                }
            }
            empty_lanes(&acc, out);
        }
        hits
    }
}

/// Cells the counting kernel reads: pooled cells, or a grid's classes (a class alone is a
/// pooled cell with that class in its top byte and no class bits: a quarter of the memory
/// traffic where only the classes are counted, as in exact scores).
pub(super) trait Pooled {
    /// Cell `i` as a pooled cell.
    fn at(&self, i: usize) -> u32;
}

impl Pooled for [u32] {
    #[inline]
    fn at(&self, i: usize) -> u32 {
        self[i]
    }
}

impl Pooled for [u8] {
    #[inline]
    fn at(&self, i: usize) -> u32 {
        u32::from(self[i]) << 24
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
        // Pooled cells: the class's bit and the class in the top byte.
        let pooled: Vec<u32> = values
            .iter()
            .map(|&v| 1 << v | u32::from(v) << 24)
            .collect();
        let mut lanes = [0u32; 32];
        let hits = scored.count_pooled(&pooled[..], 5, &offs, 3, &mut lanes);
        for (slot, &(c, _)) in classes.iter().enumerate() {
            let expected = offs
                .iter()
                .filter(|&&o| values[(5 + o) as usize] == c)
                .count();
            assert_eq!(lanes[slot] as usize, expected, "class {c}");
        }
        assert!(lanes[classes.len()..].iter().all(|&n| n == 0));
        let expected = offs
            .iter()
            .filter(|&&o| values[(5 + o) as usize] == 3)
            .count();
        assert_eq!(hits as usize, expected);
        // The classes alone count the same.
        let mut again = [0u32; 32];
        scored.count_pooled(&values[..], 5, &offs, 0, &mut again);
        assert_eq!(again, lanes);
    }
}
