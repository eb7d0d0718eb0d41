//! What lets the splat stage run in vector lanes: integer conversions from the floats' bits
//! (baseline x86-64 has no vector float-to-int with clamps) and the lookup tables of the
//! splats' rows and of the visible points, and the groups of lanes points are projected in.

use crate::scoring_view::ScoringView;

/// Splats at most this wide are drawn as fixed-width rows.
pub(super) const NARROW: usize = 4;

/// Per splat width up to [`NARROW`], the bits that leave a row's lanes past the splat as they
/// are (all ones, so the key's minimum with a lane keeps the lane).
pub(super) const PAST_SPLAT: [[u32; NARROW]; NARROW + 1] = {
    let mut past = [[0; NARROW]; NARROW + 1];
    let mut size = 0;
    while size <= NARROW {
        let mut j = size;
        while j < NARROW {
            past[size][j] = u32::MAX;
            j += 1;
        }
        size += 1;
    }
    past
};

/// Per mask of eight lanes, the lanes set in it in order (the rest 0).
pub(super) const VISIBLE_AMONG_EIGHT: [[u8; 8]; 256] = {
    let mut picks = [[0; 8]; 256];
    let mut mask = 0;
    while mask < 256 {
        let (mut lane, mut count) = (0, 0);
        while lane < 8 {
            if mask >> lane & 1 == 1 {
                picks[mask][count] = lane as u8;
                count += 1;
            }
            lane += 1;
        }
        mask += 1;
    }
    picks
};

/// Points projected per block (whole groups of [`LANES`]).
pub(super) const BLOCK: usize = 256;

/// Points projected together: a vector of 16 floats (AVX-512), two of 8 (AVX2). Whole
/// eights, for the visible list.
pub(super) const LANES: usize = 16;
const _: () = assert!(BLOCK.is_multiple_of(LANES) && LANES.is_multiple_of(8));

/// Groups of [`LANES`] in a block.
pub(super) const GROUPS: usize = BLOCK / LANES;

/// The group of [`LANES`] values of `values` from `start`.
#[inline(always)]
pub(super) fn group<T>(values: &[T], start: usize) -> &[T; LANES] {
    match values[start..start + LANES].try_into() {
        Ok(group) => group,
        Err(_) => unreachable!("a slice of LANES values"),
    }
}

/// The last block of a view's points, copied with zeros past the view's end so that it
/// holds whole groups of [`LANES`].
#[derive(Debug)]
pub(super) struct Tail {
    x: [f32; BLOCK],
    y: [f32; BLOCK],
    z: [f32; BLOCK],
    flat: [u8; BLOCK],
    class: [u8; BLOCK],
}

impl Default for Tail {
    fn default() -> Self {
        Tail {
            x: [0.0; BLOCK],
            y: [0.0; BLOCK],
            z: [0.0; BLOCK],
            flat: [0; BLOCK],
            class: [0; BLOCK],
        }
    }
}

impl Tail {
    /// The x, y, z, flatness and class of `view`'s `lanes` points from `start` (at most
    /// [`BLOCK`]): the view's own where it holds that many, else a copy padded with zeros.
    #[inline(always)]
    pub(super) fn lanes<'a>(
        &'a mut self,
        view: &'a ScoringView,
        start: usize,
        lanes: usize,
    ) -> Lanes<'a> {
        let end = start + lanes;
        if end <= view.len() {
            return Lanes {
                x: &view.x[start..end],
                y: &view.y[start..end],
                z: &view.z[start..end],
                flat: &view.flat[start..end],
                class: &view.class[start..end],
            };
        }
        let held = view.len() - start;
        self.x[..held].copy_from_slice(&view.x[start..]);
        self.y[..held].copy_from_slice(&view.y[start..]);
        self.z[..held].copy_from_slice(&view.z[start..]);
        self.flat[..held].copy_from_slice(&view.flat[start..]);
        self.class[..held].copy_from_slice(&view.class[start..]);
        self.x[held..lanes].fill(0.0);
        self.y[held..lanes].fill(0.0);
        self.z[held..lanes].fill(0.0);
        self.flat[held..lanes].fill(0);
        self.class[held..lanes].fill(0);
        Lanes {
            x: &self.x[..lanes],
            y: &self.y[..lanes],
            z: &self.z[..lanes],
            flat: &self.flat[..lanes],
            class: &self.class[..lanes],
        }
    }
}

/// A block's points in whole groups of [`LANES`] ([`Tail::lanes`]).
pub(super) struct Lanes<'a> {
    /// x, view frame, metres.
    pub x: &'a [f32],
    /// y, view frame, metres.
    pub y: &'a [f32],
    /// z, view frame, metres.
    pub z: &'a [f32],
    /// 1 on a horizontal surface.
    pub flat: &'a [u8],
    /// Class id (the map's taxonomy).
    pub class: &'a [u8],
}

/// Adding this rounds an f32 below 2²² in magnitude to the nearest integer (ties to even):
/// 1.5 · 2²³, whose bit pattern has no fraction bits left.
pub(super) const ROUNDER: f32 = 12_582_912.0;

/// The bit pattern of [`ROUNDER`].
pub(super) const ROUNDER_BITS: i32 = 0x4B40_0000;

/// The shift of [`shifted_pixel`], 2²⁰.
pub(super) const SHIFT: f32 = 1_048_576.0;

/// How far from 0 a splat's centre is kept, pixels: [`SHIFT`] less 16, so that the edges of
/// splats up to 31 pixels wide stay within ±[`SHIFT`]. (An edge beyond belongs to a splat
/// far off any image, which is not drawn whatever its edges.)
pub(super) const NEAR_SHIFT: f32 = SHIFT - 16.0;

/// The pixel of image coordinate `x` (pixel edges at integers, |x| ≤ 2²⁰), plus [`SHIFT`]:
/// ⌊x + 2²⁰⌋ in f32, which snaps x to 1/8 pixel first, exactly as the GPU backend computes it.
/// (`floor` is one instruction with SSE4.1 and later, which every copy that `pulp` dispatches
/// to has; emulating it with adds and compares took 18% of each rendering.)
#[inline]
pub(super) fn shifted_pixel(x: f32) -> f32 {
    (x + SHIFT).floor()
}

/// `x as u32` for 0 ≤ x < 2²⁴, from the float's bits: the mantissa with its leading one,
/// shifted right by what the exponent leaves of it (a saturating cast runs lane by lane: with
/// the row-by-row splats below, the change took 12–14% off each particle's time).
#[inline]
pub(super) fn truncate_below_2_24(x: f32) -> u32 {
    let bits = x.to_bits();
    let shift = (150 - (bits >> 23) as i32).clamp(0, 31) as u32;
    ((bits & 0x7F_FFFF) | 0x80_0000).wrapping_shr(shift)
}

/// An integral f32 below 2²¹ in magnitude as an i32, without a saturating cast.
#[inline]
pub(super) fn to_i32(integral: f32) -> i32 {
    (integral + ROUNDER).to_bits() as i32 - ROUNDER_BITS
}
