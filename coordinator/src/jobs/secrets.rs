//! Lease secrets: each lease carries a secret that only the worker it was issued to learns, and
//! every call about the lease must carry it. A worker id alone (the status lists them all) lets
//! no other client renew, complete, release or fail a lease, fetch its meshes, or blame its
//! objects for a crash.
//!
//! A secret is an HMAC-SHA-256, under the job's own random key, of the worker id, shard and
//! attempt: nothing per lease is stored, a restarted coordinator checks the secrets it issued
//! before (the key is in the job state), and a crash report about a lease that has since
//! expired can still be checked.

use super::coordinator::Coordinator;
use crate::error::CoordinatorError;
use crate::store::{Batch, Store};
use hmac::{Hmac, Mac};
use sha2::Sha256;

/// The job state's key for [`LeaseKey`].
const META_KEY: &str = "lease_key";

/// The job's key for lease secrets.
#[derive(Clone)]
pub(super) struct LeaseKey([u8; 32]);

// Never printed.
impl std::fmt::Debug for LeaseKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("LeaseKey(..)")
    }
}

impl LeaseKey {
    /// The job's key from its state, made (from the operating system's randomness) and stored
    /// when the job has none yet: a new job, or one an earlier version created.
    pub(super) fn load_or_make(store: &Store) -> Result<LeaseKey, CoordinatorError> {
        if let Some(hex_key) = store.get_meta::<String>(META_KEY)? {
            let bytes = hex::decode(&hex_key)
                .ok()
                .and_then(|b| <[u8; 32]>::try_from(b).ok())
                .ok_or_else(|| {
                    CoordinatorError::store(store.path(), "the stored lease key is not 32 bytes")
                })?;
            return Ok(LeaseKey(bytes));
        }
        let mut key = [0u8; 32];
        getrandom::fill(&mut key).map_err(|e| {
            CoordinatorError::store(
                store.path(),
                format!("no randomness for the lease key: {e}"),
            )
        })?;
        let mut b = Batch::default();
        b.meta(META_KEY, &hex::encode(key));
        store.commit(b)?;
        Ok(LeaseKey(key))
    }

    /// The secret of `attempt` of `shard` issued to `worker`, as hex.
    pub(super) fn secret(&self, worker: &str, shard: u32, attempt: u32) -> String {
        hex::encode(self.mac(worker, shard, attempt).finalize().into_bytes())
    }

    fn mac(&self, worker: &str, shard: u32, attempt: u32) -> Hmac<Sha256> {
        // Infallible: HMAC takes a key of any length.
        let mut m = <Hmac<Sha256> as Mac>::new_from_slice(&self.0).expect("HMAC takes any key");
        // The id's length first, so no two (id, shard, attempt) share an input.
        m.update(&(worker.len() as u64).to_le_bytes());
        m.update(worker.as_bytes());
        m.update(&shard.to_le_bytes());
        m.update(&attempt.to_le_bytes());
        m
    }
}

impl Coordinator {
    /// Whether `secret` is the one issued with `attempt` of `shard` to `worker` (compared in
    /// constant time); [`CoordinatorError::WrongSecret`] when not.
    pub fn check_secret(
        &self,
        worker: &str,
        shard: u32,
        attempt: u32,
        secret: &str,
    ) -> Result<(), CoordinatorError> {
        let ok = hex::decode(secret).is_ok_and(|given| {
            self.lease_key
                .mac(worker, shard, attempt)
                .verify_slice(&given)
                .is_ok()
        });
        if ok {
            Ok(())
        } else {
            Err(CoordinatorError::WrongSecret { shard, attempt })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn secrets_are_per_worker_shard_and_attempt_and_survive_a_reopen() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.redb");
        let (a, again) = {
            let store = Store::open(&path).unwrap();
            let k = LeaseKey::load_or_make(&store).unwrap();
            let again = LeaseKey::load_or_make(&store).unwrap();
            (k, again)
        };
        let s = a.secret("w-1", 3, 2);
        assert_eq!(s, again.secret("w-1", 3, 2));
        assert_ne!(s, a.secret("w-2", 3, 2));
        assert_ne!(s, a.secret("w-1", 4, 2));
        assert_ne!(s, a.secret("w-1", 3, 3));
        // "w-1" + shard 3 must not read as "w-13" + another shard.
        assert_ne!(a.secret("w-1", 3, 2), a.secret("w-13", 3, 2));
        let reopened = LeaseKey::load_or_make(&Store::open(&path).unwrap()).unwrap();
        assert_eq!(s, reopened.secret("w-1", 3, 2));
        let other = tempfile::tempdir().unwrap();
        let fresh =
            LeaseKey::load_or_make(&Store::open(&other.path().join("s.redb")).unwrap()).unwrap();
        assert_ne!(s, fresh.secret("w-1", 3, 2), "each job its own key");
        assert!(!format!("{a:?}").contains(&hex::encode(a.0)));
    }
}
