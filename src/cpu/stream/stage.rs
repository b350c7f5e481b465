//! One stage of the streamed chain (module docs of [`super`]): a blur or a source, its ring of
//! output rows and the rows it can make as its input rows arrive.

use super::BLOCK;
use crate::cpu::lanes::{Lanes, MarginRow};
use crate::cpu::pyramid::reflect101;
use crate::cpu::simd::{align64, Real};
use std::ops::Range;

/// Output rows a stage keeps. A later stage lags its input by 2 rows (a blur's window), so H_o
/// runs 8 rows behind E_o (10 from a stripe's first rows), and the band O_o − H_o reads O_o's
/// rows from where H_o was when the step began: at most a block and 10 rows back from O_o's
/// newest row, when the block ends the image and every stage catches up. [`Stage::row`]
/// asserts it. A power of two, so a row's slot is a mask (~2% of a frame over `% (BLOCK + 12)`).
pub(super) const CAP: usize = 32;
const _: () = assert!(CAP.is_power_of_two() && CAP >= BLOCK + 12);

/// The most values per 64-byte cache line (16 f32; a row in lanes is whole lines, so every
/// row of an aligned buffer is aligned: a misaligned 64-byte load spans two lines and costs
/// two).
pub(super) const LINE: usize = 16;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Kind {
    /// B ∗ input, same size.
    Blur,
    /// The input rows themselves (E_o for o > 0, read from the plane the octave before wrote
    /// in this octave's lanes).
    Source,
    /// The input rows copied into the lanes (E_o for o > 0, written row-major by an octave cut
    /// into column strips; with octave spacing, every level G_k, the image included).
    Copy,
    /// Octave spacing: row i is level G_{k+1}'s row i (the even columns of the blur's row 2i)
    /// expanded horizontally as `pyrUp` does ([`crate::cpu::lanes::expand_row`]); its height
    /// is G_{k+1}'s.
    Expand,
    /// Octave spacing: `pyrUp(G_{k+1})`, from the expanded rows (vertical pass).
    Up,
}

/// One stage of the chain: its output size and layout, its ring of output rows and the next
/// row it will emit. A blur stage reads its input rows where they are (the previous stage's
/// ring, or the image): vertical pass first, then horizontal ([`crate::cpu::lanes`]), so it keeps
/// no ring of its own input.
#[derive(Clone, Debug)]
pub(super) struct Stage<E> {
    pub(super) kind: Kind,
    pub(super) lanes: Lanes<E>,
    pub(super) h: usize,
    /// The last `CAP` output rows, slot = row % CAP, each starting on a 64-byte line (see
    /// [`Stage::slot`]); empty for a source stage, whose rows are its input's.
    pub(super) out: Vec<E>,
    /// The next row to make (`usize::MAX` before the first input row).
    pub(super) next: usize,
}

impl<E: Real> Stage<E> {
    /// A stage whose ring has room for rows of `len` values (at least `lanes.len()`; column
    /// strips lend one ring to each other, see [`Self::lend`]), or none (`len` 0).
    pub(super) fn new(kind: Kind, lanes: Lanes<E>, h: usize, len: usize) -> Stage<E> {
        assert!(len == 0 || len >= lanes.len());
        Stage {
            kind,
            lanes,
            h,
            out: match (kind, len) {
                (Kind::Source, _) | (_, 0) => Vec::new(),
                _ => vec![E::ZERO; CAP * len + LINE],
            },
            next: usize::MAX,
        }
    }

    /// Swaps rings with `other` (of the same chain position in another column strip): the
    /// strips of a stripe run one after the other, and one ring in cache for all of them
    /// beats one per strip (~170 KB each at 640 columns; a 1920x1080 frame had 48).
    pub(super) fn lend(&mut self, other: &mut Stage<E>) {
        std::mem::swap(&mut self.out, &mut other.out);
    }

    /// Where row `y`'s slot starts in `out`: the first line-aligned value, then whole lines per
    /// row. Taken from the pointer each time, so a clone (another allocation) is aligned too.
    pub(super) fn slot(&self, y: usize) -> usize {
        align64(&self.out) + (y % CAP) * self.lanes.len()
    }

    #[inline(always)]
    pub(super) fn row(&self, y: usize) -> &[E] {
        debug_assert_ne!(
            self.kind,
            Kind::Source,
            "a source stage's rows are its input's"
        );
        assert!(
            y < self.next && y + CAP >= self.next,
            "row {y} is not in the ring (next {}, h {}, {:?})",
            self.next,
            self.h,
            self.lanes
        );
        let s = self.slot(y);
        &self.out[s..s + self.lanes.len()]
    }

    /// Input row `k` has arrived (rows arrive in order): returns the output rows that can now
    /// be made (a source stage's row is the input row itself, read where it is).
    pub(super) fn accept(&mut self, k: usize) -> Range<usize> {
        match self.kind {
            Kind::Source | Kind::Copy => {
                self.next = k + 1;
                k..k + 1
            }
            Kind::Expand => {
                // Input row k is the blur's: even rows make a row.
                if self.next == usize::MAX {
                    self.next = k.div_ceil(2);
                }
                if k % 2 == 1 {
                    return self.next..self.next;
                }
                self.next = k / 2 + 1;
                k / 2..k / 2 + 1
            }
            Kind::Up => {
                // Input row i is an expanded row; output row y needs rows y/2 − 1 ..= y/2 + 1
                // (reflected at the top, the last repeated at the bottom).
                let half = self.h.div_ceil(2);
                if self.next == usize::MAX {
                    self.next = if k == 0 { 0 } else { 2 * (k + 1) };
                }
                let end = if k + 1 == half {
                    self.h
                } else {
                    (2 * k).min(self.h)
                };
                let start = self.next;
                self.next = end.max(start);
                start..self.next
            }
            Kind::Blur => {
                if self.next == usize::MAX {
                    // The first input row: from the image's top edge every row can be made
                    // (reflect-101), from inside a stripe only rows with two real rows above.
                    self.next = if k == 0 { 0 } else { k + 2 };
                }
                // Output row y needs input rows y − 2 ..= min(y + 2, h − 1).
                let end = if k + 1 == self.h {
                    self.h
                } else {
                    (k + 1).saturating_sub(2)
                };
                let start = self.next;
                self.next = end.max(start);
                start..self.next
            }
        }
    }

    /// The input rows y − 2 ..= y + 2 of output row `y` (reflected here).
    #[inline(always)]
    pub(super) fn inputs<'a>(&self, y: usize, input: impl Fn(usize) -> &'a [E]) -> [&'a [E]; 5] {
        debug_assert_eq!(self.kind, Kind::Blur);
        let h = self.h;
        // A macro: `array::map`, or a closure called five times, was left out of line (~2% of
        // a frame).
        macro_rules! r {
            ($d:expr) => {
                input(reflect101(y as isize + $d, h))
            };
        }
        [r!(-2), r!(-1), r!(0), r!(1), r!(2)]
    }

    /// Makes output row `y` of a blur stage from `input(row)`, the input rows in its lanes,
    /// with `margin` for the vertical pass.
    pub(super) fn make<'a>(
        &mut self,
        y: usize,
        input: impl Fn(usize) -> &'a [E],
        margin: &mut MarginRow<E>,
    ) {
        let rows = self.inputs(y, input);
        let (lanes, s) = (self.lanes, self.slot(y));
        assert!(rows.iter().all(|r| r.len() == lanes.len()));
        let out = &mut self.out[s..s + lanes.len()];
        // SAFETY: every row and `out` hold `lanes.len()` values (asserted).
        unsafe {
            crate::cpu::lanes::blur(lanes, rows.map(|r| r.as_ptr()), margin, out.as_mut_ptr())
        };
    }

    /// Makes row `y` of a copy stage from `row`, row-major, with `flat` and `margin` as
    /// [`Self::make_from_image`]'s.
    pub(super) fn make_copy(
        &mut self,
        y: usize,
        row: &[E],
        flat: &mut [E],
        margin: &mut MarginRow<E>,
    ) {
        debug_assert_eq!(self.kind, Kind::Copy);
        let (lanes, s) = (self.lanes, self.slot(y));
        let out = &mut self.out[s..s + lanes.len()];
        crate::cpu::lanes::copy_image_row(lanes, row, flat, margin, out);
    }

    /// Makes expanded row `i` of an expand stage from the blur's row 2i (`row`), with
    /// `margin` for the half row.
    pub(super) fn make_expand(&mut self, i: usize, row: &[E], margin: &mut MarginRow<E>) {
        let (lanes, s) = (self.lanes, self.slot(i));
        let out = &mut self.out[s..s + lanes.len()];
        crate::cpu::lanes::expand_row(lanes, row, margin, out);
    }

    /// Makes row `y` of an up stage from the expanded rows `input(i)` (`half` of them).
    pub(super) fn make_up<'a>(&mut self, y: usize, half: usize, input: impl Fn(usize) -> &'a [E]) {
        let j = y / 2;
        let prev = match (j, half) {
            (0, 1) => 0,
            (0, _) => 1,
            _ => j - 1,
        };
        let next = (j + 1).min(half - 1);
        let (lanes, s) = (self.lanes, self.slot(y));
        let out = &mut self.out[s..s + lanes.len()];
        let even = y.is_multiple_of(2);
        crate::cpu::lanes::up_row(lanes, input(prev), input(j), input(next), even, out);
    }

    /// The same from row-major input rows (the image), with `flat` for the vertical pass
    /// ([`crate::cpu::lanes::flat_len`] values, zero past the row).
    pub(super) fn make_from_image<'a>(
        &mut self,
        y: usize,
        input: impl Fn(usize) -> &'a [E],
        flat: &mut [E],
        margin: &mut MarginRow<E>,
    ) {
        let rows = self.inputs(y, input);
        let (lanes, s) = (self.lanes, self.slot(y));
        let out = &mut self.out[s..s + lanes.len()];
        crate::cpu::lanes::blur_image(lanes, rows, flat, margin, out);
    }
}
