//! Cutting the catalog into fixed shards: shard k always holds the same objects.

use crate::catalog::{Catalog, CatalogEntry};

#[derive(Debug, Clone)]
pub struct ShardPlan {
    pub shard_size: usize,
    pub shards: usize,
}

impl ShardPlan {
    pub fn new(catalog: &Catalog, shard_size: usize) -> Self {
        let size = shard_size.max(1);
        Self {
            shard_size: size,
            shards: catalog.entries.len().div_ceil(size),
        }
    }

    pub fn objects<'a>(&self, catalog: &'a Catalog, shard: u32) -> &'a [CatalogEntry] {
        let start = (shard as usize * self.shard_size).min(catalog.entries.len());
        let end = (start + self.shard_size).min(catalog.entries.len());
        &catalog.entries[start..end]
    }
}
