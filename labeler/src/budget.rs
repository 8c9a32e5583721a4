//! A time budget for labelling one object: the farm gives every object a deadline so that one
//! pathological mesh cannot hold a worker (and its lease) for ever.
//!
//! The deadline lives in a thread-local because one object is labelled on one thread from start
//! to end; the physics loops stop stepping once it has passed, and [`label_mesh`] checks it
//! between stages, so a late object ends in [`LabelError::Timeout`] and never in an annotation
//! computed from cut-short trials. Without a deadline nothing changes: same steps, same bytes.
//!
//! [`label_mesh`]: crate::annotate::label_mesh
//! [`LabelError::Timeout`]: crate::annotate::LabelError::Timeout

use std::cell::Cell;
use std::time::{Duration, Instant};

thread_local! {
    static DEADLINE: Cell<Option<Instant>> = const { Cell::new(None) };
}

/// Runs `f` with `budget` (from now) as this thread's labelling deadline, restoring the previous
/// one afterwards (also when `f` panics).
pub fn with_budget<T>(budget: Option<Duration>, f: impl FnOnce() -> T) -> T {
    struct Restore(Option<Instant>);
    impl Drop for Restore {
        fn drop(&mut self) {
            DEADLINE.with(|d| d.set(self.0));
        }
    }
    let deadline = budget.map(|b| Instant::now() + b);
    let _restore = Restore(DEADLINE.with(|d| d.replace(deadline)));
    f()
}

/// Whether this thread's deadline, if any, has passed.
pub fn expired() -> bool {
    DEADLINE
        .with(|d| d.get())
        .is_some_and(|t| Instant::now() >= t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn budget_applies_inside_and_is_restored() {
        assert!(!expired());
        with_budget(Some(Duration::ZERO), || {
            assert!(expired());
            with_budget(None, || assert!(!expired()));
            assert!(expired());
        });
        assert!(!expired());
    }
}

#[cfg(test)]
mod stage_tests {
    use super::*;

    #[test]
    fn the_budget_covers_the_stages_before_the_physics() {
        // One tilted triangle: it parses, then has no hull volume. Past its budget it must end as a
        // timeout as soon as parsing is over, not run on to the hull.
        let flat = b"v 0 0 0\nv 1 0 0\nv 0 1 1\nf 1 2 3\n";
        let params = crate::Params::default();
        let late = with_budget(Some(Duration::ZERO), || {
            crate::label_bytes("flat.obj", flat, &params)
        });
        assert!(
            matches!(late, Err(crate::LabelError::Timeout { .. })),
            "{late:?}"
        );
        let on_time = crate::label_bytes("flat.obj", flat, &params);
        assert!(
            !matches!(on_time, Err(crate::LabelError::Timeout { .. }) | Ok(_)),
            "{on_time:?}"
        );
    }
}
