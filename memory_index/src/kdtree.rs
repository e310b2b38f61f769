//! Layer 1: an exact k-nearest-within-radius search under the weighted Manhattan distance.
//!
//! Points are stored pre-multiplied by the weights, so the weighted distance is a plain L1
//! distance. The tree is implicit (a permuted array, median split along the widest dimension,
//! small ranges scanned linearly), built once, and queried without allocating: the result
//! buffer is a fixed-capacity array on the stack.

use crate::features::SCENARIO_DIM;

/// Most candidates layer 1 can hand to layer 2.
pub const MAX_CANDIDATES: usize = 64;
const LEAF_SIZE: usize = 12;

pub type Point = [f32; SCENARIO_DIM];

fn l1(a: &Point, b: &Point) -> f32 {
    let mut d = 0.0;
    for k in 0..SCENARIO_DIM {
        d += (a[k] - b[k]).abs();
    }
    d
}

/// The k best (distance, slot) pairs seen so far, sorted by distance then slot.
#[derive(Clone, Copy, Debug)]
pub struct Candidates {
    items: [(f32, u32); MAX_CANDIDATES],
    len: usize,
    k: usize,
}

impl Candidates {
    pub fn new(k: usize) -> Self {
        Self {
            items: [(0.0, 0); MAX_CANDIDATES],
            len: 0,
            k: k.clamp(1, MAX_CANDIDATES),
        }
    }

    pub fn as_slice(&self) -> &[(f32, u32)] {
        &self.items[..self.len]
    }

    /// Distance a new point must beat (infinite while not full).
    fn bound(&self) -> f32 {
        if self.len < self.k {
            f32::INFINITY
        } else {
            self.items[self.len - 1].0
        }
    }

    /// Keeps (distance, slot) if it is among the k best; ties go to the lower slot.
    pub fn offer(&mut self, distance: f32, slot: u32) {
        let worse = |a: (f32, u32), b: (f32, u32)| a.0 > b.0 || (a.0 == b.0 && a.1 > b.1);
        if self.len == self.k && !worse(self.items[self.len - 1], (distance, slot)) {
            return;
        }
        let mut i = if self.len < self.k {
            self.len += 1;
            self.len - 1
        } else {
            self.len - 1
        };
        while i > 0 && worse(self.items[i - 1], (distance, slot)) {
            self.items[i] = self.items[i - 1];
            i -= 1;
        }
        self.items[i] = (distance, slot);
    }
}

/// State of one query while it walks the tree.
struct Search<'a> {
    query: &'a Point,
    radius: f32,
    out: &'a mut Candidates,
    offsets: Point,
}

/// Static tree over points; `slot` values returned by queries index the caller's arrays.
#[derive(Clone, Debug, Default)]
pub struct KdTree {
    points: Vec<Point>,
    slots: Vec<u32>,
    /// Split dimension of the node whose median sits at each position (widest spread).
    split_dims: Vec<u8>,
}

impl KdTree {
    pub fn build(points: &[Point]) -> Self {
        let mut order: Vec<u32> = (0..points.len() as u32).collect();
        let mut split_dims = vec![0u8; points.len()];
        build_range(points, &mut order, &mut split_dims);
        Self {
            points: order.iter().map(|&i| points[i as usize]).collect(),
            slots: order,
            split_dims,
        }
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The `out.k` nearest points strictly within `radius` of `query`.
    pub fn nearest_within(&self, query: &Point, radius: f32, out: &mut Candidates) {
        let mut search = Search {
            query,
            radius,
            out,
            offsets: [0.0; SCENARIO_DIM],
        };
        self.search(0, self.points.len(), &mut search, 0.0);
    }

    /// `search.offsets[k]` is a lower bound of |query[k] - x[k]| for every point x of the
    /// range, and `lower_bound` their sum: a lower bound of the L1 distance to the whole range
    /// (Arya and Mount's incremental distance), which prunes far better than the split distance
    /// alone.
    fn search(&self, lo: usize, hi: usize, s: &mut Search, lower_bound: f32) {
        if hi - lo <= LEAF_SIZE {
            for i in lo..hi {
                let d = l1(&self.points[i], s.query);
                if d < s.radius {
                    s.out.offer(d, self.slots[i]);
                }
            }
            return;
        }
        let mid = lo + (hi - lo) / 2;
        let dim = self.split_dims[mid] as usize;
        let diff = s.query[dim] - self.points[mid][dim];
        let d = l1(&self.points[mid], s.query);
        if d < s.radius {
            s.out.offer(d, self.slots[mid]);
        }
        let (near, far) = if diff < 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.search(near.0, near.1, s, lower_bound);
        // Every point across the split is at least |diff| away along `dim`.
        let old = s.offsets[dim];
        let far_bound = lower_bound - old + diff.abs();
        if far_bound < s.radius && far_bound <= s.out.bound() {
            s.offsets[dim] = diff.abs();
            self.search(far.0, far.1, s, far_bound);
            s.offsets[dim] = old;
        }
    }

    /// The same answer by scanning every point: the reference for tests and benchmarks.
    pub fn nearest_within_linear(&self, query: &Point, radius: f32, out: &mut Candidates) {
        for (p, &slot) in self.points.iter().zip(&self.slots) {
            let d = l1(p, query);
            if d < radius {
                out.offer(d, slot);
            }
        }
    }
}

fn build_range(points: &[Point], order: &mut [u32], split_dims: &mut [u8]) {
    if order.len() <= LEAF_SIZE {
        return;
    }
    // Split the widest dimension: cycling through dimensions wastes levels on the discrete
    // instruction sign and on narrow features.
    let mut low = [f32::INFINITY; SCENARIO_DIM];
    let mut high = [f32::NEG_INFINITY; SCENARIO_DIM];
    for &i in order.iter() {
        for k in 0..SCENARIO_DIM {
            low[k] = low[k].min(points[i as usize][k]);
            high[k] = high[k].max(points[i as usize][k]);
        }
    }
    let dim = (0..SCENARIO_DIM)
        .max_by(|&a, &b| {
            (high[a] - low[a])
                .total_cmp(&(high[b] - low[b]))
                .then(b.cmp(&a))
        })
        .unwrap_or(0);
    let mid = order.len() / 2;
    order.select_nth_unstable_by(mid, |&a, &b| {
        points[a as usize][dim].total_cmp(&points[b as usize][dim])
    });
    split_dims[mid] = dim as u8;
    let (left, rest) = order.split_at_mut(mid);
    let (left_dims, rest_dims) = split_dims.split_at_mut(mid);
    build_range(points, left, left_dims);
    build_range(points, &mut rest[1..], &mut rest_dims[1..]);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn candidates_keep_the_k_best_in_order() {
        let mut c = Candidates::new(3);
        for (d, s) in [(5.0, 1), (1.0, 2), (3.0, 3), (0.5, 4), (3.0, 0)] {
            c.offer(d, s);
        }
        assert_eq!(c.as_slice(), &[(0.5, 4), (1.0, 2), (3.0, 0)]);
    }

    #[test]
    fn tree_equals_linear_scan() {
        // Deterministic pseudo-random points, including many duplicates.
        let mut x = 12345u64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x % 1000) as f32 / 10.0
        };
        let points: Vec<Point> = (0..5000)
            .map(|_| std::array::from_fn(|_| (next() / 5.0).round()))
            .collect();
        let tree = KdTree::build(&points);
        for _ in 0..300 {
            let q: Point = std::array::from_fn(|_| next() / 5.0);
            for (k, radius) in [(1, 5.0), (10, 12.0), (64, 30.0), (10, f32::INFINITY)] {
                let (mut a, mut b) = (Candidates::new(k), Candidates::new(k));
                tree.nearest_within(&q, radius, &mut a);
                tree.nearest_within_linear(&q, radius, &mut b);
                assert_eq!(a.as_slice(), b.as_slice());
            }
        }
    }
}
