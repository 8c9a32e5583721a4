//! Cutting the catalog into fixed shards: shard k always holds the same objects.

use crate::catalog::{Catalog, CatalogEntry};

/// How the catalog is cut into shards.
#[derive(Debug, Clone)]
pub struct ShardPlan {
    /// Objects per shard (the last shard may hold fewer).
    pub shard_size: usize,
    /// Number of shards.
    pub shards: usize,
}

impl ShardPlan {
    /// The plan for `catalog` in shards of `shard_size` objects (at least 1).
    pub fn new(catalog: &Catalog, shard_size: usize) -> Self {
        let size = shard_size.max(1);
        Self {
            shard_size: size,
            shards: catalog.len().div_ceil(size),
        }
    }

    /// Where `shard`'s entries are in the catalog (empty past the end).
    pub fn range(&self, catalog: &Catalog, shard: u32) -> std::ops::Range<usize> {
        let start = (shard as usize)
            .saturating_mul(self.shard_size)
            .min(catalog.len());
        let end = start.saturating_add(self.shard_size).min(catalog.len());
        start..end
    }

    /// The catalog entries of `shard`, in catalog order (empty past the end).
    pub fn objects(&self, catalog: &Catalog, shard: u32) -> Vec<CatalogEntry> {
        catalog.entries(self.range(catalog, shard))
    }

    /// How many objects `shard` holds.
    pub fn count(&self, catalog: &Catalog, shard: u32) -> usize {
        self.range(catalog, shard).len()
    }
}
