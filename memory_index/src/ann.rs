//! The approximate index (HNSW, hnsw_rs 0.3) for searches that span a whole block in the
//! embedding's dimensions: the "without two-layer retrieval" ablation scores every record of
//! the style's block by one cosine over `[weighted S * scale, embedding]` (389 dimensions with
//! all-MiniLM-L6-v2). Below [`HNSW_MIN_BLOCK_RECORDS`] the exact scan is faster and is used;
//! above it the index is built on the block's first such search and kept until the memory
//! changes (only with the `hnsw` feature; without it every search is exact). Layer 1 of the full method stays on the exact k-d tree: five dimensions are where
//! trees win (docs/BENCHMARKS.md, `bench retrieval`).

#[cfg(feature = "hnsw")]
use hnsw_rs::prelude::{Distance, Hnsw};

/// Blocks of at least this many records are searched through HNSW, smaller ones exactly:
/// `bench retrieval` (docs/BENCHMARKS.md) measured no gain at 10k records (1.4 against 1.7 ms
/// p50, recall 0.986) and 7x at 100k (1.9 against 13.6 ms, recall 0.999); this lies between.
pub const HNSW_MIN_BLOCK_RECORDS: usize = 50_000;

/// The graph's parameters, chosen by `bench retrieval` for recall of at least 0.99 of the
/// exact best record at the sizes HNSW is used for (ef 64 gave 0.988 at 100k records).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct HnswParams {
    /// Links per node and layer (M).
    pub max_connections: usize,
    /// Candidates explored while inserting.
    pub ef_construction: usize,
    /// Candidates explored per search.
    pub ef_search: usize,
}

impl Default for HnswParams {
    fn default() -> Self {
        Self {
            max_connections: 16,
            ef_construction: 200,
            ef_search: 200,
        }
    }
}

#[cfg(feature = "hnsw")]
/// 1 - cosine of unit vectors. hnsw_rs's own `DistDot` asserts that the dot product is at most
/// one, which float rounding of two equal unit vectors breaks (a panic in a search); this one
/// clamps instead.
#[derive(Clone, Copy, Debug, Default)]
pub struct UnitCosineDistance;

#[cfg(feature = "hnsw")]
impl Distance<f32> for UnitCosineDistance {
    fn eval(&self, a: &[f32], b: &[f32]) -> f32 {
        (1.0 - crate::memory::dot(a, b)).max(0.0)
    }
}

/// An HNSW graph over unit rows, each named by its slot in the block.
#[cfg(feature = "hnsw")]
pub struct UnitIndex {
    graph: Hnsw<'static, f32, UnitCosineDistance>,
    params: HnswParams,
    len: usize,
}

#[cfg(feature = "hnsw")]
impl std::fmt::Debug for UnitIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UnitIndex")
            .field("len", &self.len)
            .field("params", &self.params)
            .finish()
    }
}

#[cfg(feature = "hnsw")]
impl UnitIndex {
    /// Indexes `rows` (unit length, equal dimensions; row i is slot i), inserting on every
    /// core.
    pub fn build(rows: &[Vec<f32>], params: HnswParams) -> Self {
        let graph = Hnsw::new(
            params.max_connections,
            rows.len().max(1),
            16,
            params.ef_construction,
            UnitCosineDistance,
        );
        let batch: Vec<(&[f32], usize)> = rows
            .iter()
            .enumerate()
            .map(|(slot, row)| (row.as_slice(), slot))
            .collect();
        graph.parallel_insert_slice(&batch);
        Self {
            graph,
            params,
            len: rows.len(),
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The slot of the row nearest to the unit `query` and its cosine (`None`: empty index).
    pub fn best(&self, query: &[f32]) -> Option<(usize, f32)> {
        self.graph
            .search(query, 1, self.params.ef_search)
            .first()
            .map(|n| (n.d_id, 1.0 - n.distance))
    }
}

#[cfg(all(test, feature = "hnsw"))]
mod tests {
    use super::*;

    fn unit(mut v: Vec<f32>) -> Vec<f32> {
        let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        v.iter_mut().for_each(|x| *x /= n);
        v
    }

    #[test]
    fn equal_unit_vectors_are_at_distance_zero_not_a_panic() {
        let v = unit(
            (0..389)
                .map(|i| ((i * 7 % 13) as f32).sin() + 0.1)
                .collect(),
        );
        let d = UnitCosineDistance.eval(&v, &v);
        assert!((0.0..1e-6).contains(&d), "{d}");
        // Rounding can put the dot product of "unit" vectors above one.
        let longer: Vec<f32> = v.iter().map(|x| x * 1.000_01).collect();
        assert_eq!(UnitCosineDistance.eval(&v, &longer), 0.0);
    }

    #[test]
    fn the_index_finds_the_row_a_query_was_taken_from() {
        let rows: Vec<Vec<f32>> = (0..500)
            .map(|r| {
                unit(
                    (0..32)
                        .map(|i| ((r * 31 + i * 17) as f32 * 0.37).sin())
                        .collect(),
                )
            })
            .collect();
        let index = UnitIndex::build(&rows, HnswParams::default());
        assert_eq!(index.len(), 500);
        for slot in [0, 17, 250, 499] {
            let (found, cosine) = index.best(&rows[slot]).expect("non-empty");
            assert_eq!(found, slot);
            assert!((cosine - 1.0).abs() < 1e-5, "{cosine}");
        }
    }
}
