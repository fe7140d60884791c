//! Ball-ball neighbour list: a Verlet list with a skin, rebuilt only when some ball has moved
//! more than half the skin since the last build, and carrying each pair's contact history.
//!
//! Pairs are kept sorted by (i, j), which is the order of the plain all-pairs loop, so forces
//! are summed in the same order and results are bit-identical with or without the list.

use crate::impacts::ContactHistory;
use crate::math::Vec3;

/// A candidate pair i < j. Its contact history lies beside it in [`NeighborList::histories`]:
/// most listed pairs do not touch, and the step's test of them then reads these 12 bytes only.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PairSlot {
    /// First ball.
    pub i: u32,
    /// Second ball, j > i.
    pub j: u32,
    /// Whether the pair touched at the last step; always equal to its history's `active`.
    pub active: bool,
}

/// Verlet list of ball pairs closer than 2 r + skin.
#[derive(Clone, Debug, Default)]
pub struct NeighborList {
    /// Candidate pairs, sorted by (i, j).
    pub pairs: Vec<PairSlot>,
    /// Shear spring and impact record of each pair (inactive when not touching), parallel to
    /// `pairs`. Change them through [`NeighborList::set_history`] or keep `PairSlot::active`
    /// equal to `active` here.
    pub histories: Vec<ContactHistory>,
    reference: Vec<Vec3>,
    /// Number of rebuilds so far.
    pub rebuilds: u64,
    cells: Vec<u32>,
    scratch: Vec<PairSlot>,
    merged: Vec<PairSlot>,
    merged_histories: Vec<ContactHistory>,
    /// An upper bound on how far any ball has moved since the last build [m], from the speeds
    /// reported through [`NeighborList::drifted`].
    drift_bound: f64,
}

impl NeighborList {
    /// Rebuild if any ball moved more than skin / 2 since the last build (always when skin = 0).
    pub fn update(&mut self, x: &[Vec3], radius: f64, skin: f64) {
        let needs = self.reference.len() != x.len() || skin == 0.0 || {
            let largest2 = x.iter().zip(&self.reference).map(|(a, b)| (a - b).norm_squared()).fold(0.0, f64::max);
            // The bound restarts from the largest displacement found (rounded up).
            self.drift_bound = largest2.sqrt() * (1.0 + 1e-9);
            largest2 > 0.25 * skin * skin
        };
        if needs {
            self.rebuild(x, radius, skin);
        }
    }

    /// [`NeighborList::update`] for a caller that reports every step through
    /// [`NeighborList::drifted`]: the check over all balls is skipped while the reported drift
    /// cannot have reached half the skin, so the list is rebuilt at the same steps as with the
    /// check at every step, at a fraction of its cost.
    pub fn update_tracked(&mut self, x: &[Vec3], radius: f64, skin: f64) {
        if self.reference.len() == x.len() && skin > 0.0 && self.drift_bound <= 0.5 * skin {
            return;
        }
        self.update(x, radius, skin);
    }

    /// Record a step in which no ball moved faster than `max_speed` [m/s] for `dt` [s].
    pub fn drifted(&mut self, max_speed: f64, dt: f64) {
        // The margins cover the rounding of x += v dt (relative 1e-9, absolute 1e-15 m a step).
        self.drift_bound += max_speed * dt * (1.0 + 1e-9) + 1e-15;
    }

    /// Set the contact history of listed pair `k` (and its `active` flag with it).
    pub fn set_history(&mut self, k: usize, history: ContactHistory) {
        self.pairs[k].active = history.active;
        self.histories[k] = history;
    }

    /// Heap bytes held by the list now.
    pub fn heap_bytes(&self) -> usize {
        let slot = std::mem::size_of::<PairSlot>();
        let history = std::mem::size_of::<ContactHistory>();
        (self.pairs.capacity() + self.scratch.capacity() + self.merged.capacity()) * slot
            + (self.histories.capacity() + self.merged_histories.capacity()) * history
            + self.reference.capacity() * std::mem::size_of::<Vec3>()
            + self.cells.capacity() * 4
    }

    /// Build the list anew, keeping the history of pairs that stay listed.
    pub fn rebuild(&mut self, x: &[Vec3], radius: f64, skin: f64) {
        let cutoff = 2.0 * radius + skin;
        let cutoff2 = cutoff * cutoff;
        let mut fresh = std::mem::take(&mut self.scratch);
        fresh.clear();
        let n = x.len();
        let new_slot = |i: usize, j: usize| PairSlot { i: i as u32, j: j as u32, active: false };
        if n <= 64 {
            for i in 0..n {
                for j in (i + 1)..n {
                    if (x[j] - x[i]).norm_squared() < cutoff2 {
                        fresh.push(new_slot(i, j));
                    }
                }
            }
        } else {
            self.cell_pairs(x, cutoff, &mut fresh);
        }
        // Merge the old histories in: both lists are sorted by (i, j). A pair still in contact
        // stays listed even beyond the cutoff (possible only with a skin of ~0), so that the
        // step loop sees it separate and records its impact event.
        let mut merged = std::mem::take(&mut self.merged);
        let mut merged_histories = std::mem::take(&mut self.merged_histories);
        merged.clear();
        merged_histories.clear();
        let mut old = self.pairs.iter().zip(&self.histories).peekable();
        for slot in fresh.drain(..) {
            while let Some((o, h)) = old.next_if(|(o, _)| (o.i, o.j) < (slot.i, slot.j)) {
                if o.active {
                    merged.push(*o);
                    merged_histories.push(h.clone());
                }
            }
            match old.next_if(|(o, _)| (o.i, o.j) == (slot.i, slot.j)) {
                Some((o, h)) => {
                    merged.push(*o);
                    merged_histories.push(h.clone());
                }
                None => {
                    merged.push(slot);
                    merged_histories.push(ContactHistory::default());
                }
            }
        }
        for (o, h) in old.filter(|(o, _)| o.active) {
            merged.push(*o);
            merged_histories.push(h.clone());
        }
        self.scratch = fresh;
        self.merged = std::mem::replace(&mut self.pairs, merged);
        self.merged_histories = std::mem::replace(&mut self.histories, merged_histories);
        self.reference.clear();
        self.reference.extend_from_slice(x);
        self.drift_bound = 0.0;
        self.rebuilds += 1;
    }

    /// Cell-list search for large charges: cells of edge >= cutoff, 27-cell stencil.
    fn cell_pairs(&mut self, x: &[Vec3], cutoff: f64, out: &mut Vec<PairSlot>) {
        let (mut lo, mut hi) = (x[0], x[0]);
        for p in x {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let dims: [usize; 3] = std::array::from_fn(|k| (((hi[k] - lo[k]) / cutoff).floor() as usize + 1).max(1));
        let cell_of = |p: &Vec3| -> [usize; 3] { std::array::from_fn(|k| (((p[k] - lo[k]) / cutoff) as usize).min(dims[k] - 1)) };
        let n_cells = dims[0] * dims[1] * dims[2];
        // Counting sort of balls by cell: `starts` indexes into `self.cells`.
        let mut starts = vec![0u32; n_cells + 1];
        let flat = |c: [usize; 3]| (c[2] * dims[1] + c[1]) * dims[0] + c[0];
        for p in x {
            starts[flat(cell_of(p)) + 1] += 1;
        }
        for c in 0..n_cells {
            starts[c + 1] += starts[c];
        }
        self.cells.resize(x.len(), 0);
        let mut fill = starts.clone();
        for (i, p) in x.iter().enumerate() {
            let c = flat(cell_of(p));
            self.cells[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        let cutoff2 = cutoff * cutoff;
        let mut near: Vec<u32> = Vec::new();
        for (i, p) in x.iter().enumerate() {
            let c = cell_of(p);
            near.clear();
            for dz in -1i64..=1 {
                for dy in -1i64..=1 {
                    for dx in -1i64..=1 {
                        let q = [c[0] as i64 + dx, c[1] as i64 + dy, c[2] as i64 + dz];
                        if (0..3).any(|k| q[k] < 0 || q[k] >= dims[k] as i64) {
                            continue;
                        }
                        let f = flat([q[0] as usize, q[1] as usize, q[2] as usize]);
                        for &j in &self.cells[starts[f] as usize..starts[f + 1] as usize] {
                            if j as usize > i && (x[j as usize] - p).norm_squared() < cutoff2 {
                                near.push(j);
                            }
                        }
                    }
                }
            }
            near.sort_unstable();
            out.extend(near.iter().map(|&j| PairSlot { i: i as u32, j, active: false }));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::SplitMix64;

    #[test]
    fn cell_list_finds_exactly_the_all_pairs_set() {
        let mut rng = SplitMix64::new(3);
        let x: Vec<Vec3> = (0..500).map(|_| Vec3::new(rng.uniform(), rng.uniform(), rng.uniform()) * 0.3).collect();
        let mut cells = NeighborList::default();
        cells.rebuild(&x, 0.01, 0.002);
        let mut brute = Vec::new();
        for i in 0..x.len() {
            for j in (i + 1)..x.len() {
                if (x[j] - x[i]).norm() < 0.022 {
                    brute.push((i as u32, j as u32));
                }
            }
        }
        let got: Vec<(u32, u32)> = cells.pairs.iter().map(|p| (p.i, p.j)).collect();
        assert!(!brute.is_empty());
        assert_eq!(got, brute);
    }

    #[test]
    fn rebuild_keeps_history_of_surviving_pairs() {
        let x = vec![Vec3::zeros(), Vec3::new(0.0195, 0.0, 0.0), Vec3::new(0.5, 0.0, 0.0)];
        let mut list = NeighborList::default();
        list.update(&x, 0.01, 0.001);
        assert_eq!(list.pairs.len(), 1);
        list.set_history(0, ContactHistory { shear: Vec3::new(1.0, 2.0, 3.0), active: true, ..ContactHistory::default() });
        let moved = vec![Vec3::zeros(), Vec3::new(0.0195, 0.0, 0.0), Vec3::new(0.02, 0.005, 0.0)];
        list.update(&moved, 0.01, 0.001);
        assert_eq!(list.pairs.len(), 3);
        assert_eq!(list.histories[0].shear, Vec3::new(1.0, 2.0, 3.0));
        assert!(list.pairs[0].active && !list.pairs[1].active);
        // Tracked updates wait for the reported drift to reach half the skin.
        let nudged = vec![Vec3::zeros(), Vec3::new(0.0195, 0.0, 0.0), Vec3::new(0.5, 0.0, 0.0)];
        list.update_tracked(&nudged, 0.01, 0.001);
        assert_eq!(list.pairs.len(), 3, "no drift reported: the list stays");
        list.drifted(1.0, 0.0006);
        list.update_tracked(&nudged, 0.01, 0.001);
        assert_eq!(list.pairs.len(), 1, "0.6 mm > skin / 2 reported: checked and rebuilt");
        list.update(&moved, 0.01, 0.001);
        list.set_history(0, ContactHistory { shear: Vec3::new(1.0, 2.0, 3.0), active: true, ..ContactHistory::default() });
        assert_eq!(list.histories[1].shear, Vec3::zeros());
        // A pair still touching stays listed beyond the cutoff, with its history.
        let apart = vec![Vec3::zeros(), Vec3::new(0.5, 0.0, 0.0), Vec3::new(0.02, 0.005, 0.0)];
        list.update(&apart, 0.01, 0.001);
        assert_eq!(list.pairs, vec![PairSlot { i: 0, j: 1, active: true }, PairSlot { i: 0, j: 2, active: false }]);
        assert_eq!(list.histories[0].shear, Vec3::new(1.0, 2.0, 3.0));
    }
}
