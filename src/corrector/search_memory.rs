//! What the corrector's point loop remembers of each query's last search, so that most queries
//! of the next iteration skip it (docs/ARCHITECTURE.md §5). Used by the eight-lane AVX2 loop
//! ([`super::point_block8`]); the answers, and so every pose, are those of the search, bit for
//! bit.
//!
//! The descent moves the registration a little per iteration, so a query `q` (an observed
//! point in the model frame) moves to `q'` with `δ = ‖q' − q‖` small. The packed grid's scan
//! returns the first candidate at the minimum distance over the list of the query's cell.
//! After a search at `q` the loop keeps `q`, its cell, the nearest candidate `s₁` (its
//! coordinates) and the distance `d₂` of the second nearest over the same list, less
//! [`MARGIN`].
//!
//! If `q'` lies in the same cell (found as the scan finds it) and `δ + ‖q' − s₁‖ ≤ d₂ − MARGIN`,
//! the scan would search the same list, and every other candidate `s` of it is farther from
//! `q'` than `s₁`: `‖q' − s‖ ≥ ‖q − s‖ − δ ≥ d₂ − δ > ‖q' − s₁‖`. The answer at `q'` is `s₁`,
//! the only candidate at the minimum, so ties do not arise; its distance is computed with the
//! scan's operations in the scan's order, giving the scan's bits. A list of one candidate
//! (`d₂` = +∞) keeps it, and an empty list (no candidate: +∞ from +∞ coordinates) keeps +∞,
//! while the query stays in its cell. `q` stays the point of the last search while later
//! queries pass, so `δ` is the whole move since it. The margin, 1e-5 in units of D against a
//! float distance's rounding of about 1e-7 there, keeps the inequalities strict for the
//! computed distances as well as the exact ones. A non-finite query never passes (`δ` is
//! NaN).
//!
//! The loop ([`super::point_block8`]) tests a window of sixteen blocks; a block with half its
//! queries or more to search (every block of the first evaluation) is searched whole and its
//! memory stored by register, and the other queries to search are packed into a list
//! (a permutation per block, no branch per lane), searched eight at a time and remembered lane
//! by lane. The scan gives the second distance with the nearest (`nn::block8`'s `scan` with
//! `SECOND`). Then every block adds its terms from the memory, which by then holds each
//! query's answer.
//!
//! When it pays: the descent ([`super::solve`]) starts a memory once the keypoints' largest
//! step falls below [`START_STEP`] = 1e-3·D, and drops it for the rest of the descent when an
//! evaluation after the one that fills it answers less than [`KEEP_SHARE`] = 80% of its
//! queries. Before, the queries move by more than their gaps and a memory costs more than it
//! saves.
//!
//! Measured on a Zen 3 EPYC (AVX2, one thread; `correct` on 32 S1 instances of the mug, 20%
//! outliers, a fixed 100 iterations, tolerance 0): 94% of the queries answered from memory,
//! 10.6 → 7.2 ns per query, the same bits. That gain comes from descents that keep iterating
//! near their optimum, as S1's fixed count does. A descent that stops at convergence (every
//! default run) moves by more: on the 192-image set of docs/PERFORMANCE.md (structured-light
//! depth, ~6,000 points per estimate) a memory started from the first evaluation answered 59%
//! at the second and 73% by the fortieth, and with the rule above almost no descent starts one
//! (1,610 queries of 2.4e8), so the main job takes the time it took without it.

/// Whether the corrector remembers searches: yes, unless `CERTIPOSE_SEARCH_MEMORY=off` asks it
/// not to (to compare the two on one machine, as `CERTIPOSE_POINT_LOOP` does for the loops;
/// the corrections are the same).
pub fn enabled() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var("CERTIPOSE_SEARCH_MEMORY").as_deref() != Ok("off"))
}

/// The keypoints' largest step (units of D) below which a descent starts its memory.
pub const START_STEP: f32 = 1e-3;

/// The share of an evaluation's queries the memory must answer for the descent to keep it.
pub const KEEP_SHARE: f64 = 0.8;

/// Subtracted from the second distance (units of D), against the rounding of the distances
/// the test compares.
pub const MARGIN: f32 = 1e-5;

/// Queries per block of the memory: the eight-lane loop's.
pub const LANES: usize = 8;

/// One block of eight queries' memory, by axis.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(32))]
pub struct Memo8 {
    /// The queries at their last search.
    pub q: [[f32; LANES]; 3],
    /// Their nearest candidates' coordinates (+∞ for none).
    pub at: [[f32; LANES]; 3],
    /// The second nearest distance less [`MARGIN`] (+∞ for none); −∞ before the first search
    /// (no query passes).
    pub second: [f32; LANES],
    /// Their cells, as the scan locates them.
    pub cell: [u32; LANES],
}

impl Default for Memo8 {
    fn default() -> Self {
        Memo8 {
            q: [[0.0; LANES]; 3],
            at: [[0.0; LANES]; 3],
            second: [f32::NEG_INFINITY; LANES],
            cell: [0; LANES],
        }
    }
}

/// The memory of one point set's searches in one grid, across the evaluations of one descent.
/// Its blocks come from, and go back to, a buffer kept per thread: a descent of 6,000 points
/// would otherwise map and fault in 200 KB afresh, and a multi-start run makes thousands.
#[derive(Debug, Default)]
pub struct SearchMemory {
    pub blocks: Vec<Memo8>,
    /// Whether every block holds a search (after the first evaluation); before, every query
    /// is searched.
    pub filled: bool,
    /// Queries whose search was skipped, and queries searched, over the memory's life.
    pub skipped: u64,
    pub searched: u64,
}

impl SearchMemory {
    /// An empty memory for `points` queries (their whole blocks of eight).
    pub fn new(points: usize) -> Self {
        let mut blocks = SPARE.with(|spare| std::mem::take(&mut *spare.borrow_mut()));
        blocks.resize(points / LANES, Memo8::default());
        SearchMemory {
            blocks,
            filled: false,
            skipped: 0,
            searched: 0,
        }
    }

    /// What a query keeps of its last search's second nearest: `d1`, `d2` the nearest and
    /// second nearest squared distances over its list (+∞ for none). NaN keeps nothing.
    #[inline(always)]
    pub fn second(d1: f32, d2: f32) -> f32 {
        if d2 == f32::INFINITY {
            f32::INFINITY
        } else if !d1.is_nan() && !d2.is_nan() {
            d2.sqrt() - MARGIN
        } else {
            f32::NEG_INFINITY
        }
    }
}

thread_local! {
    /// The blocks of the last memory this thread dropped, for its next.
    static SPARE: std::cell::RefCell<Vec<Memo8>> = const { std::cell::RefCell::new(Vec::new()) };
}

impl Drop for SearchMemory {
    fn drop(&mut self) {
        let blocks = std::mem::take(&mut self.blocks);
        // During thread teardown the buffer may be gone already; then the blocks are freed.
        let _ = SPARE.try_with(|spare| {
            let mut spare = spare.borrow_mut();
            if blocks.capacity() > spare.capacity() {
                *spare = blocks;
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_second_distance_keeps_its_margin_and_nan_keeps_nothing() {
        assert_eq!(SearchMemory::second(0.01, 0.09), 0.3 - MARGIN);
        assert_eq!(SearchMemory::second(0.04, 0.04), 0.2 - MARGIN);
        assert_eq!(SearchMemory::second(0.01, f32::INFINITY), f32::INFINITY);
        assert_eq!(
            SearchMemory::second(f32::INFINITY, f32::INFINITY),
            f32::INFINITY
        );
        assert_eq!(SearchMemory::second(f32::NAN, 0.09), f32::NEG_INFINITY);
        assert_eq!(SearchMemory::second(0.01, f32::NAN), f32::NEG_INFINITY);
    }
}
