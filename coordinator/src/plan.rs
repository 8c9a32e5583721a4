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
            shards: catalog.entries.len().div_ceil(size),
        }
    }

    /// The catalog entries of `shard`, in catalog order (empty past the end).
    pub fn objects<'a>(&self, catalog: &'a Catalog, shard: u32) -> &'a [CatalogEntry] {
        let start = (shard as usize * self.shard_size).min(catalog.entries.len());
        let end = (start + self.shard_size).min(catalog.entries.len());
        &catalog.entries[start..end]
    }
}
